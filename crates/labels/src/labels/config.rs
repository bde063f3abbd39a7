//! The labels stage's settings: a pipeline's `[labels]` table and the flags of `labels auto`.

use serde::Deserialize;

use super::contact::{ContactParams, CONTACT_V2, DEFINITIONS, SOURCE};
use crate::config::ConfigError;

/// Which label sources a pipeline makes, and how the foot-contact auto-labels are found.
///
/// A pipeline file's `[labels]` table deserializes into it (unknown keys are errors), with the
/// thresholds under `[labels.contact]`; `motionlake labels auto` flattens it into its flags.
/// [`LabelsConfig::validate`] checks both the same way.
#[derive(Debug, Clone, PartialEq, Deserialize, clap::Args)]
#[serde(deny_unknown_fields)]
pub struct LabelsConfig {
    /// Make the foot-contact auto-labels (a pipeline's switch; `labels auto` always makes them).
    #[arg(skip = true)]
    #[serde(default = "yes")]
    pub auto: bool,

    /// The label source the auto-labels are written under [default: auto:contact-v2]. Thresholds
    /// other than contact-v2's need a name of their own, so that no two definitions share one;
    /// auto:contact-v1 is for contact-v1's thresholds (--adapt-speed 0 --min-excursion 0).
    #[arg(long = "to", value_name = "SOURCE")]
    #[serde(default, rename = "source")]
    pub source: Option<String>,

    /// The thresholds of the contact definition (`[labels.contact]`).
    #[command(flatten, next_help_heading = "Contact definition (leg lengths L, seconds)")]
    #[serde(default)]
    pub contact: ContactParams,
}

fn yes() -> bool {
    true
}

impl Default for LabelsConfig {
    fn default() -> Self {
        LabelsConfig { auto: true, source: None, contact: CONTACT_V2 }
    }
}

impl LabelsConfig {
    /// The source the auto-labels are written under.
    pub fn source(&self) -> &str {
        self.source.as_deref().unwrap_or(SOURCE)
    }

    /// Checks the thresholds, and that labels of other thresholds get a source of their own.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.contact.validate()?;
        let name = self.source();
        // `source` in the file, `--to` on the command line.
        let bad = |message: String| ConfigError::new("labels", "source", message).without_flag();
        if name.trim().is_empty() || name.len() > 200 || name.chars().any(char::is_control) {
            return Err(bad(format!("(--to) must be a name of 1 to 200 printable characters, not '{}'", crate::limits::clip(name, 80))));
        }
        if let Some((reserved, params)) = DEFINITIONS.iter().find(|(n, _)| *n == name) {
            if self.contact != *params {
                let version = reserved.trim_start_matches("auto:");
                let hint = if name == SOURCE { " (for example source = \"auto:contact-tight\")" } else { "" };
                return Err(bad(format!(
                    "(--to) must be given when a [labels.contact] threshold differs from {version}'s: '{reserved}' names the {version} thresholds{hint}"
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::labels::contact::CONTACT_V1;

    #[test]
    fn other_thresholds_need_a_source_of_their_own() {
        assert_eq!(LabelsConfig::default().validate(), Ok(()));
        assert_eq!(LabelsConfig::default().source(), "auto:contact-v2");
        // contact-v1's name is for contact-v1's thresholds, and only for them.
        let v1 = |contact: ContactParams| LabelsConfig { source: Some("auto:contact-v1".into()), contact, ..LabelsConfig::default() }.validate();
        assert_eq!(v1(CONTACT_V1), Ok(()));
        let e = v1(CONTACT_V2).unwrap_err().to_string();
        assert_eq!(e, "[labels] source (--to) must be given when a [labels.contact] threshold differs from contact-v1's: 'auto:contact-v1' names the contact-v1 thresholds");
        let tight = LabelsConfig { contact: ContactParams { height_on: 0.03, ..CONTACT_V2 }, ..LabelsConfig::default() };
        let e = tight.validate().unwrap_err().to_string();
        assert!(e.starts_with("[labels] source (--to) must be given"), "{e}");
        let named = LabelsConfig { source: Some("auto:contact-tight".into()), ..tight };
        assert_eq!(named.validate(), Ok(()));
        assert_eq!(named.source(), "auto:contact-tight");
    }

    #[test]
    fn thresholds_are_checked_and_named_both_ways() {
        let with = |contact: ContactParams| LabelsConfig { source: Some("x".into()), contact, ..LabelsConfig::default() }.validate().unwrap_err().to_string();
        assert_eq!(
            with(ContactParams { height_on: 0.2, ..CONTACT_V2 }),
            "[labels] contact.height_on (--height-on) (0.2) must not be above height_off (0.1): entering contact is the stricter test"
        );
        assert!(with(ContactParams { speed_window_s: 0.0, ..CONTACT_V2 }).contains("contact.speed_window_s (--speed-window-s) must be above 0"));
        assert!(with(ContactParams { floor_percentile: f32::NAN, ..CONTACT_V2 }).contains("--floor-percentile"));
        assert!(with(ContactParams { turn_min_deg: 400.0, ..CONTACT_V2 }).contains("at most 360"));
        let toml: LabelsConfig = toml::from_str("auto = true\nsource = \"auto:t\"\n[contact]\nheight_on = 0.05\n").unwrap();
        assert_eq!(toml.contact, ContactParams { height_on: 0.05, ..CONTACT_V2 });
        // A pipeline pins contact-v1 by its two v2 keys.
        let toml: LabelsConfig = toml::from_str("source = \"auto:contact-v1\"\n[contact]\nadapt_speed = 0\nmin_excursion = 0\n").unwrap();
        assert_eq!((toml.contact, toml.validate()), (CONTACT_V1, Ok(())));
        assert!(toml::from_str::<LabelsConfig>("[contact]\nheigth_on = 0.05\n").is_err(), "unknown keys are errors");
    }
}
