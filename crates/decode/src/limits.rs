//! Resource limits, checked before anything is allocated.
//!
//! Every decoder bounds what a file *declares* (frames, channels, joints, accessor counts) against
//! these numbers and against the bytes actually present, so a 200-byte file claiming
//! `Frames: 99999999999` is rejected in microseconds instead of allocating terabytes.

use serde::{Deserialize, Serialize};

/// Upper bounds for one input file. The defaults fit every real file seen so far with a wide margin.
///
/// The same struct is `[index.limits]` in a pipeline file and the `--max-*` flags of
/// `motionlake index`, so a key, its flag and its default are one field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::Args)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Largest input file read, in bytes; larger files become error rows.
    #[arg(long, value_name = "BYTES", default_value_t = Limits::default().max_file_bytes)]
    pub max_file_bytes: u64,
    /// Most frames in one take.
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_frames)]
    pub max_frames: u64,
    /// Most joints in one skeleton.
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_joints)]
    pub max_joints: u64,
    /// Most channels in one BVH file (sum over joints).
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_channels)]
    pub max_channels: u64,
    /// Most values in one take: frames × channels, and frames × joints (each joint-frame is a
    /// transform in memory, 28 bytes).
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_values)]
    pub max_values: u64,
    /// Longest line of a text format (BVH), in bytes: a real frame line is a few hundred bytes
    /// per joint, so a far longer one is binary junk or a hostile file.
    #[arg(long, value_name = "BYTES", default_value_t = Limits::default().max_line_bytes)]
    pub max_line_bytes: u64,
    /// Largest glTF buffer, declared or loaded, in bytes.
    #[arg(long, value_name = "BYTES", default_value_t = Limits::default().max_buffer_bytes)]
    pub max_buffer_bytes: u64,
    /// Most elements in one glTF accessor (keyframe times, rotations, matrices).
    #[arg(long, value_name = "N", default_value_t = Limits::default().max_accessor_count)]
    pub max_accessor_count: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_file_bytes: 1 << 30,
            max_frames: 10_000_000,
            max_joints: 4_096,
            max_channels: 6 * 4_096,
            max_values: 100_000_000,
            max_line_bytes: 16 << 20,
            max_buffer_bytes: 1 << 30,
            max_accessor_count: 50_000_000,
        }
    }
}

/// Characters of an input value that a message repeats back: enough to recognise it, never the
/// 20 MB cell of a hostile file.
pub const ECHO_CHARS: usize = 80;

/// `text` cut to `max` characters, with an ellipsis and the full length when cut.
pub fn clip(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        None => text.to_string(),
        Some((end, _)) => format!("{}… ({} characters)", &text[..end], text.chars().count()),
    }
}

/// Bytes of a file (a token, a name) shown as by [`clip`]: lossy UTF-8, at most `max`
/// characters, then an ellipsis and the full length in bytes. Reads only the bytes it shows.
pub fn clip_bytes(bytes: &[u8], max: usize) -> String {
    // A character (or a replaced invalid sequence) is at most 4 bytes, so the first 4 × (max + 1)
    // bytes hold more than `max` characters whenever there are more.
    let shown = bytes.len().min(4 * (max + 1));
    let head = String::from_utf8_lossy(&bytes[..shown]);
    match head.char_indices().nth(max) {
        None => head.into_owned(),
        Some((end, _)) => format!("{}… ({} bytes)", &head[..end], bytes.len()),
    }
}

/// A message of several lines (a TOML error repeats the offending line under its position, with
/// a caret) with every line cut as by [`clip`]; at most `max_lines` lines are kept.
pub fn clip_lines(text: &str, max: usize, max_lines: usize) -> String {
    let mut lines: Vec<String> = text.lines().take(max_lines).map(|l| clip(l, max)).collect();
    let total = text.lines().count();
    if total > max_lines {
        lines.push(format!("… ({} more lines)", total - max_lines));
    }
    lines.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_keeps_short_text_and_cuts_long_text_at_a_character() {
        assert_eq!(clip("short", 80), "short");
        assert_eq!(clip(&"a".repeat(80), 80), "a".repeat(80));
        assert_eq!(clip(&"é".repeat(81), 80), format!("{}… (81 characters)", "é".repeat(80)));
        assert_eq!(clip_bytes(b"12.5x", 80), "12.5x");
        assert_eq!(clip_bytes(&[b'7'; 81], 80), format!("{}… (81 bytes)", "7".repeat(80)));
        assert_eq!(clip_bytes("é".repeat(80).as_bytes(), 80), "é".repeat(80), "80 characters of 2 bytes are shown whole");
        assert_eq!(clip_bytes(&vec![0xff; 16 << 20], 80), format!("{}… (16777216 bytes)", "\u{fffd}".repeat(80)));
        let huge = "x".repeat(20 << 20);
        assert_eq!(clip(&huge, ECHO_CHARS).chars().count(), ECHO_CHARS + "… (20971520 characters)".chars().count());
    }

    #[test]
    fn clip_lines_cuts_every_line_and_counts_what_it_leaves_out() {
        let text = format!("TOML parse error at line 1, column 9\n  |\n1 | key = \"{}\n  |         ^\nunterminated", "v".repeat(200_000));
        let got = clip_lines(&text, 100, 10);
        assert!(got.len() < 600, "{}", got.len());
        assert!(got.starts_with("TOML parse error at line 1, column 9\n  |\n1 | key = \"vvv"));
        assert!(got.contains("(200011 characters)") && got.ends_with("  |         ^\nunterminated"), "{got}");
        assert_eq!(clip_lines("a\nb\nc\nd", 10, 2), "a\nb\n… (2 more lines)");
    }
}
