//! What a stage's settings say when a value is wrong.
//!
//! Every stage's settings are one struct that is at once a pipeline file's table (serde) and a
//! command's flags (clap), with one `validate`: this is its error, which names the key both ways.

/// A setting with a value the stage cannot use.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("[{stage}] {}{message}", self.named())]
pub struct ConfigError {
    /// The stage: the pipeline file's table, such as `index`.
    pub stage: &'static str,
    /// The key, as the pipeline file spells it (the flag is the same with `-` for `_`, and only
    /// the last part of a dotted key of a nested table); empty when the message names the keys
    /// itself.
    pub key: &'static str,
    /// What is wrong, as the end of a sentence: "must be above 0, not -1".
    pub message: String,
    /// No flag has this name (a positional argument, or a table of settings): the message
    /// names only the key.
    pub without_flag: bool,
}

impl ConfigError {
    /// The error of `key` in `stage`.
    pub fn new(stage: &'static str, key: &'static str, message: impl Into<String>) -> ConfigError {
        ConfigError { stage, key, message: message.into(), without_flag: false }
    }

    /// "key (--flag) ", "key " or nothing, before the message.
    fn named(&self) -> String {
        match (self.key, self.without_flag) {
            ("", _) => String::new(),
            (key, true) => format!("{key} "),
            // A key of a nested table (`contact.height_on`) is flagged by its last part.
            (key, false) => format!("{key} (--{}) ", key.rsplit('.').next().unwrap_or(key).replace('_', "-")),
        }
    }

    /// The same, for a key no flag is named after (a positional argument, a table).
    pub fn without_flag(mut self) -> ConfigError {
        self.without_flag = true;
        self
    }
}

/// Largest settings file read (pipelines, label maps, node and joint maps, ranges): far above any
/// real one, and a bound for a path that names a device or a huge file by mistake.
pub const MAX_SETTINGS_BYTES: u64 = 16 << 20;

/// The text of a settings file, refusing what is not a regular file or is over
/// [`MAX_SETTINGS_BYTES`] before reading it. The message says why, not which file (the caller
/// names it).
pub fn read_settings_file(path: &std::path::Path) -> Result<String, String> {
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err("not a regular file".into());
    }
    if meta.len() > MAX_SETTINGS_BYTES {
        return Err(format!("{} bytes, over the {MAX_SETTINGS_BYTES} a settings file may have", meta.len()));
    }
    std::fs::read_to_string(path).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_files_are_bounded_before_they_are_read() {
        assert!(read_settings_file(std::path::Path::new("/dev/zero")).unwrap_err().contains("not a regular file"));
        assert!(read_settings_file(std::path::Path::new("/nope.toml")).is_err());
        let text = read_settings_file(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))).unwrap();
        assert!(text.contains("motionlake-decode"));
    }

    #[test]
    fn names_the_key_as_the_file_and_the_command_line_spell_it() {
        let e = ConfigError::new("index", "gltf_fps", "must be above 0, not 0");
        assert_eq!(e.to_string(), "[index] gltf_fps (--gltf-fps) must be above 0, not 0");
        assert_eq!(ConfigError::new("index", "roots", "is empty").without_flag().to_string(), "[index] roots is empty");
        assert_eq!(ConfigError::new("experiment", "", "folds must be at least 2").to_string(), "[experiment] folds must be at least 2");
        assert_eq!(ConfigError::new("labels", "contact.height_on", "x").to_string(), "[labels] contact.height_on (--height-on) x");
    }
}
