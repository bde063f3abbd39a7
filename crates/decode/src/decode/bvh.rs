//! The project's own BVH (Biovision Hierarchy) reader.
//!
//! Input: the bytes of one `.bvh` file. Output: one [`Take`] (skeleton + local transforms).
//!
//! What it reads, because real exporters write it:
//! - any Euler order per joint; rotations compose in the listed order,
//!   `local = T(t) · R(c1) · R(c2) · R(c3)`;
//! - position channels on any joint, anywhere in the channel list: each *replaces* its component
//!   of the joint's OFFSET (Blender's and bvhio's reading; Bandai Namco files need it, since their
//!   child joints carry position channels equal to their OFFSETs);
//! - `CHANNELS 0` joints, End Sites, several ROOTs;
//! - tabs, CRLF or mixed line endings, a UTF-8 BOM, blank lines, frames wrapped over several lines
//!   (values are read as one stream, so line breaks inside the motion carry no meaning);
//! - numbers such as `1e-5`, `+3.2`, `.5`, `-.5`; joint names with `:` or spaces.
//!
//! What it rejects, with a [`DecodeError`] naming the line:
//! empty, binary or gzip input; missing HIERARCHY or MOTION; unbalanced braces; unknown channel
//! names; a CHANNELS count that disagrees with its names; words, NaN or infinity among the numbers;
//! fewer values than declared; zero, negative or non-finite frame time; declared sizes over the
//! [`Limits`] or larger than the remaining bytes could possibly hold (checked before allocating).
//!
//! Deliberate leniency, each reported in [`Take::warnings`]:
//! - values or text after the last declared frame are ignored; many exporters end files with a
//!   stray partial line or an extra frame;
//! - a file that ends inside its last declared frame keeps its whole frames. A resampling script
//!   in public archives writes `Frames: (n+1)/2` over n/2 frames, so such files exist; losing the
//!   take for one missing frame would be worse. [`decode_strict`] refuses them; a shortfall of
//!   more than one frame is always an error.
//!
//! The hierarchy is parsed with an explicit stack, never recursion, so depth cannot overflow.

use glam::{Quat, Vec3};

use super::{DecodeError, ErrorKind};
use crate::limits::Limits;
use crate::motion::{Channel, Joint, Motion, Skeleton, Take};

/// Bytes inspected for NUL characters to recognise binary input.
const SNIFF_BYTES: usize = 4096;
/// No real joint has more channels than this; larger counts are garbage.
const MAX_CHANNELS_PER_JOINT: u64 = 64;

/// Rejects a file with a line longer than `max` bytes, naming the line (one pass, before parsing).
///
/// A text no longer than `max` has no such line, and that is every ordinary file: the byte-by-byte
/// scan this replaces was 8 % of `index`. Longer texts are scanned with `memchr`.
fn check_line_lengths(text: &[u8], max: u64) -> Result<(), DecodeError> {
    if text.len() as u64 <= max {
        return Ok(());
    }
    let mut line = 1;
    let mut start = 0;
    for end in memchr::memchr_iter(b'\n', text).chain(std::iter::once(text.len())) {
        let length = (end - start) as u64;
        if length > max {
            return Err(DecodeError::at_line(ErrorKind::Limit, line, format!("line is {length} bytes, over the limit of {max} (max_line_bytes)")));
        }
        line += 1;
        start = end + 1;
    }
    Ok(())
}

/// Decodes one BVH file, keeping the whole frames of a file that ends inside its last declared
/// frame (with a warning).
pub fn decode(bytes: &[u8], limits: &Limits) -> Result<Take, DecodeError> {
    decode_bvh(bytes, limits, false)
}

/// Decodes one BVH file as [`decode`] does, but a file that holds fewer frames than it declares
/// is an error even when only the last one is short (`index --strict`).
pub fn decode_strict(bytes: &[u8], limits: &Limits) -> Result<Take, DecodeError> {
    decode_bvh(bytes, limits, true)
}

fn decode_bvh(bytes: &[u8], limits: &Limits, strict: bool) -> Result<Take, DecodeError> {
    if bytes.len() as u64 > limits.max_file_bytes {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("file is {} bytes, over the limit of {} (max_file_bytes)", bytes.len(), limits.max_file_bytes),
        ));
    }
    let text = sniff(bytes)?;
    check_line_lengths(text, limits.max_line_bytes)?;
    let mut lexer = Lexer { bytes: text, pos: 0 };
    let (mut skeleton, layout) = parse_hierarchy(&mut lexer, limits)?;
    let (frames, frame_time) = parse_motion_header(&mut lexer, layout.channel_count, skeleton.len(), limits)?;
    let mut warnings = Vec::new();
    let motion = parse_motion(&mut lexer, frames, frame_time, &layout, &skeleton, strict, &mut warnings)?;
    if frames == 0 {
        warnings.push("MOTION declares 0 frames".to_string());
    }
    skeleton.joints.shrink_to_fit();
    Ok(Take { clip: String::new(), skeleton, motion, warnings })
}

/// Rejects input that is not BVH text and strips a UTF-8 byte order mark.
fn sniff(bytes: &[u8]) -> Result<&[u8], DecodeError> {
    if bytes.starts_with(&[0x1f, 0x8b]) {
        return Err(DecodeError::new(ErrorKind::NotThisFormat, "gzip-compressed data, not BVH text (decompress it first)"));
    }
    let head = &bytes[..bytes.len().min(SNIFF_BYTES)];
    if head.contains(&0) {
        return Err(DecodeError::new(ErrorKind::NotThisFormat, "binary data (NUL bytes), not BVH text"));
    }
    let text = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    if text.iter().all(|&b| is_space(b)) {
        return Err(DecodeError::new(ErrorKind::Empty, "file is empty"));
    }
    Ok(text)
}

#[inline(always)]
fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c)
}

/// A whitespace tokenizer that keeps byte offsets, so errors can name lines cheaply after the fact.
struct Lexer<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Lexer<'a> {
    fn skip_space(&mut self) {
        while self.pos < self.bytes.len() && is_space(self.bytes[self.pos]) {
            self.pos += 1;
        }
    }

    /// The next token and its start offset. Braces are tokens of their own even when glued to a word.
    fn next(&mut self) -> Option<(&'a [u8], usize)> {
        self.skip_space();
        let start = self.pos;
        let b = self.bytes;
        if start >= b.len() {
            return None;
        }
        if b[start] == b'{' || b[start] == b'}' {
            self.pos += 1;
            return Some((&b[start..start + 1], start));
        }
        while self.pos < b.len() && !is_space(b[self.pos]) && b[self.pos] != b'{' && b[self.pos] != b'}' {
            self.pos += 1;
        }
        Some((&b[start..self.pos], start))
    }

    /// The rest of the current line (up to a brace), trimmed: joint names may contain spaces.
    fn rest_of_line(&mut self) -> (&'a [u8], usize) {
        let b = self.bytes;
        while self.pos < b.len() && matches!(b[self.pos], b' ' | b'\t') {
            self.pos += 1;
        }
        let start = self.pos;
        while self.pos < b.len() && !matches!(b[self.pos], b'\n' | b'\r' | b'{' | b'}') {
            self.pos += 1;
        }
        let mut end = self.pos;
        while end > start && is_space(b[end - 1]) {
            end -= 1;
        }
        (&b[start..end], start)
    }

    /// 1-based line number of a byte offset.
    fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.bytes.len());
        1 + self.bytes[..end].iter().filter(|&&b| b == b'\n').count()
    }

    fn err(&self, kind: ErrorKind, offset: usize, message: impl Into<String>) -> DecodeError {
        DecodeError::at_line(kind, self.line_of(offset), message)
    }

    /// An error at the end of the file, placed on its last non-blank line.
    fn eof_err(&self, message: impl Into<String>) -> DecodeError {
        self.err(ErrorKind::Syntax, self.last_content(), message)
    }

    fn last_content(&self) -> usize {
        self.bytes.iter().rposition(|&b| !is_space(b)).unwrap_or(0)
    }
}

/// Where each joint's values sit in a frame, precomputed once so the per-frame loop only indexes.
struct ChannelLayout {
    channel_count: usize,
    /// Per joint: value index of the x, y, z position channel, if any.
    position: Vec<[Option<u32>; 3]>,
    /// Per joint: range into `rotation_channels`.
    rotation_span: Vec<(u32, u32)>,
    /// (value index, axis) for every rotation channel, joints in order, channels in listed order.
    rotation_channels: Vec<(u32, u8)>,
}

fn lossy(token: &[u8]) -> String {
    crate::limits::clip_bytes(token, crate::limits::ECHO_CHARS)
}

fn parse_f64_token(lexer: &Lexer, token: &[u8], offset: usize, what: &str) -> Result<f64, DecodeError> {
    let value = std::str::from_utf8(token).ok().and_then(|s| s.parse::<f64>().ok());
    match value {
        // Offsets become f32 translations: a value finite only in f64 would turn into infinity.
        Some(v) if v.is_finite() && (v as f32).is_finite() => Ok(v),
        _ => Err(lexer.err(ErrorKind::BadNumber, offset, format!("{what}: expected a finite number, found '{}'", lossy(token)))),
    }
}

/// One entry of the open-block stack.
enum Open {
    Joint(usize),
    EndSite(usize),
}

fn parse_hierarchy(lexer: &mut Lexer, limits: &Limits) -> Result<(Skeleton, ChannelLayout), DecodeError> {
    match lexer.next() {
        Some((b"HIERARCHY", _)) => {}
        Some((t, at)) => {
            return Err(lexer.err(ErrorKind::Syntax, at, format!("expected HIERARCHY at the start of the file, found '{}'", lossy(t))))
        }
        None => return Err(DecodeError::new(ErrorKind::Empty, "file is empty")),
    }
    let mut joints: Vec<Joint> = Vec::new();
    let mut has_offset: Vec<bool> = Vec::new();
    let mut has_channels: Vec<bool> = Vec::new();
    let mut stack: Vec<Open> = Vec::new();
    // A ROOT/JOINT/End Site header waits for its `{`.
    let mut pending: Option<Open> = None;
    let mut channel_total: u64 = 0;
    loop {
        let Some((token, at)) = lexer.next() else {
            return Err(lexer.eof_err(if joints.is_empty() {
                "file ends inside HIERARCHY before any ROOT".to_string()
            } else {
                format!("file ends inside HIERARCHY ({} unclosed braces, no MOTION section)", stack.len())
            }));
        };
        if pending.is_some() && token != b"{" {
            return Err(lexer.err(ErrorKind::Syntax, at, format!("expected '{{' after the joint header, found '{}'", lossy(token))));
        }
        match token {
            b"ROOT" | b"JOINT" => {
                let is_root = token == b"ROOT";
                let parent = match stack.last() {
                    None if is_root => None,
                    Some(Open::Joint(p)) if !is_root => Some(*p),
                    Some(Open::EndSite(_)) => {
                        return Err(lexer.err(ErrorKind::Syntax, at, "a joint cannot be declared inside an End Site"))
                    }
                    None => return Err(lexer.err(ErrorKind::Syntax, at, "JOINT outside any ROOT (missing ROOT or too many '}')")),
                    Some(Open::Joint(_)) => {
                        return Err(lexer.err(ErrorKind::Syntax, at, "ROOT inside another joint (missing '}')"))
                    }
                };
                let (name, name_at) = lexer.rest_of_line();
                if name.is_empty() {
                    return Err(lexer.err(ErrorKind::Syntax, name_at, "joint without a name"));
                }
                if joints.len() as u64 >= limits.max_joints {
                    return Err(lexer.err(
                        ErrorKind::Limit,
                        at,
                        format!("more than {} joints (max_joints)", limits.max_joints),
                    ));
                }
                let name = String::from_utf8(name.to_vec())
                    .map_err(|_| lexer.err(ErrorKind::Syntax, name_at, "joint name is not valid UTF-8"))?;
                joints.push(Joint { name, parent, offset: [0.0; 3], end_site: None, channels: Vec::new() });
                has_offset.push(false);
                has_channels.push(false);
                pending = Some(Open::Joint(joints.len() - 1));
            }
            b"End" => {
                match lexer.next() {
                    Some((b"Site", _)) => {}
                    Some((t, a)) => return Err(lexer.err(ErrorKind::Syntax, a, format!("expected 'Site' after 'End', found '{}'", lossy(t)))),
                    None => return Err(lexer.eof_err("file ends after 'End'")),
                }
                match stack.last() {
                    Some(Open::Joint(p)) => pending = Some(Open::EndSite(*p)),
                    _ => return Err(lexer.err(ErrorKind::Syntax, at, "End Site outside a joint")),
                }
            }
            b"{" => match pending.take() {
                Some(open) => stack.push(open),
                None => return Err(lexer.err(ErrorKind::Syntax, at, "unexpected '{' (no ROOT, JOINT or End Site before it)")),
            },
            b"}" => {
                if stack.pop().is_none() {
                    return Err(lexer.err(ErrorKind::Syntax, at, "unbalanced '}' in HIERARCHY"));
                }
            }
            b"OFFSET" => {
                let mut v = [0.0f64; 3];
                for (axis, slot) in v.iter_mut().enumerate() {
                    let (t, a) = lexer.next().ok_or_else(|| lexer.eof_err("file ends inside OFFSET"))?;
                    *slot = parse_f64_token(lexer, t, a, &format!("OFFSET {}", ["x", "y", "z"][axis]))?;
                }
                match stack.last() {
                    Some(Open::Joint(j)) => {
                        if has_offset[*j] {
                            return Err(lexer.err(ErrorKind::Syntax, at, format!("joint '{}' has two OFFSETs", joints[*j].name)));
                        }
                        has_offset[*j] = true;
                        joints[*j].offset = v;
                    }
                    Some(Open::EndSite(j)) => joints[*j].end_site = Some(v),
                    None => return Err(lexer.err(ErrorKind::Syntax, at, "OFFSET outside a joint")),
                }
            }
            b"CHANNELS" => {
                let Some(Open::Joint(j)) = stack.last() else {
                    return Err(lexer.err(ErrorKind::Syntax, at, "CHANNELS outside a joint"));
                };
                let j = *j;
                if std::mem::replace(&mut has_channels[j], true) {
                    return Err(lexer.err(ErrorKind::Syntax, at, format!("joint '{}' has two CHANNELS lines", joints[j].name)));
                }
                let (t, a) = lexer.next().ok_or_else(|| lexer.eof_err("file ends inside CHANNELS"))?;
                let count: u64 = std::str::from_utf8(t)
                    .ok()
                    .and_then(|s| s.parse().ok())
                    .ok_or_else(|| lexer.err(ErrorKind::Syntax, a, format!("CHANNELS count must be a whole number, found '{}'", lossy(t))))?;
                if count > MAX_CHANNELS_PER_JOINT {
                    return Err(lexer.err(ErrorKind::Limit, a, format!("CHANNELS {count} on joint '{}' is absurd", joints[j].name)));
                }
                channel_total += count;
                if channel_total > limits.max_channels {
                    return Err(lexer.err(ErrorKind::Limit, a, format!("more than {} channels in total (max_channels)", limits.max_channels)));
                }
                let mut channels = Vec::with_capacity(count as usize);
                for listed in 0..count {
                    let Some((t, a)) = lexer.next() else {
                        return Err(lexer.eof_err("file ends inside CHANNELS"));
                    };
                    match std::str::from_utf8(t).ok().and_then(Channel::from_name) {
                        Some(c) => channels.push(c),
                        None if is_keyword(t) => {
                            return Err(lexer.err(
                                ErrorKind::Syntax,
                                a,
                                format!("CHANNELS declares {count} channels for '{}' but lists {listed}", joints[j].name),
                            ))
                        }
                        None => return Err(lexer.err(ErrorKind::Syntax, a, format!("unknown channel name '{}'", lossy(t)))),
                    }
                }
                // One name too many means the count is wrong; say so instead of a confusing error later.
                let save = lexer.pos;
                if let Some((t, a)) = lexer.next() {
                    if std::str::from_utf8(t).ok().and_then(Channel::from_name).is_some() {
                        return Err(lexer.err(
                            ErrorKind::Syntax,
                            a,
                            format!("CHANNELS declares {count} channels for '{}' but lists more", joints[j].name),
                        ));
                    }
                }
                lexer.pos = save;
                joints[j].channels = channels;
            }
            b"MOTION" => {
                if !stack.is_empty() || joints.is_empty() {
                    let msg = if joints.is_empty() { "MOTION before any ROOT".to_string() } else { format!("MOTION with {} unclosed braces in HIERARCHY", stack.len()) };
                    return Err(lexer.err(ErrorKind::Syntax, at, msg));
                }
                break;
            }
            other => {
                return Err(lexer.err(ErrorKind::Syntax, at, format!("unexpected '{}' in HIERARCHY", lossy(other))));
            }
        }
    }
    if let Some(j) = has_offset.iter().position(|h| !h) {
        return Err(DecodeError::new(ErrorKind::Syntax, format!("joint '{}' has no OFFSET", joints[j].name)));
    }
    let layout = channel_layout(&joints);
    Ok((Skeleton { joints }, layout))
}

fn is_keyword(t: &[u8]) -> bool {
    matches!(t, b"JOINT" | b"ROOT" | b"End" | b"OFFSET" | b"CHANNELS" | b"MOTION" | b"{" | b"}")
}

fn channel_layout(joints: &[Joint]) -> ChannelLayout {
    let mut position = Vec::with_capacity(joints.len());
    let mut rotation_span = Vec::with_capacity(joints.len());
    let mut rotation_channels = Vec::new();
    let mut index = 0u32;
    for joint in joints {
        let mut pos = [None; 3];
        let start = rotation_channels.len() as u32;
        for c in &joint.channels {
            if c.is_position() {
                pos[c.axis()] = Some(index);
            } else {
                rotation_channels.push((index, c.axis() as u8));
            }
            index += 1;
        }
        position.push(pos);
        rotation_span.push((start, rotation_channels.len() as u32));
    }
    ChannelLayout { channel_count: index as usize, position, rotation_span, rotation_channels }
}

fn parse_motion_header(lexer: &mut Lexer, channels: usize, joints: usize, limits: &Limits) -> Result<(usize, f64), DecodeError> {
    // `Frames:` and `Frame Time:` may also be written with a space before the colon.
    let (t, at) = lexer.next().ok_or_else(|| lexer.eof_err("file ends after MOTION (no 'Frames:' line)"))?;
    match t {
        b"Frames:" => {}
        b"Frames" => expect(lexer, b":", "after 'Frames'")?,
        _ => return Err(lexer.err(ErrorKind::Syntax, at, format!("expected 'Frames:' after MOTION, found '{}'", lossy(t)))),
    }
    let (t, frames_at) = lexer.next().ok_or_else(|| lexer.eof_err("file ends after 'Frames:'"))?;
    let at = frames_at;
    let declared: u64 = std::str::from_utf8(t).ok().and_then(|s| s.parse().ok()).ok_or_else(|| {
        lexer.err(ErrorKind::Syntax, at, format!("frame count must be a whole number ≥ 0, found '{}'", lossy(t)))
    })?;
    if declared > limits.max_frames {
        return Err(lexer.err(ErrorKind::Limit, at, format!("declares {declared} frames, over the limit of {} (max_frames)", limits.max_frames)));
    }
    let values = declared.saturating_mul(channels as u64);
    if values > limits.max_values {
        return Err(lexer.err(
            ErrorKind::Limit,
            at,
            format!("declares {declared} frames × {channels} channels = {values} values, over the limit of {} (max_values)", limits.max_values),
        ));
    }
    // Joints without channels still get a transform per frame, and need no bytes in the file.
    let transforms = declared.saturating_mul(joints as u64);
    if transforms > limits.max_values {
        return Err(lexer.err(
            ErrorKind::Limit,
            at,
            format!("declares {declared} frames × {joints} joints = {transforms} transforms, over the limit of {} (max_values)", limits.max_values),
        ));
    }
    let (t, at) = lexer.next().ok_or_else(|| lexer.eof_err("file ends before 'Frame Time:'"))?;
    if t != b"Frame" {
        return Err(lexer.err(ErrorKind::Syntax, at, format!("expected 'Frame Time:', found '{}'", lossy(t))));
    }
    let (t, at) = lexer.next().ok_or_else(|| lexer.eof_err("file ends inside 'Frame Time:'"))?;
    match t {
        b"Time:" => {}
        b"Time" => expect(lexer, b":", "after 'Frame Time'")?,
        _ => return Err(lexer.err(ErrorKind::Syntax, at, format!("expected 'Frame Time:', found 'Frame {}'", lossy(t)))),
    }
    let (t, at) = lexer.next().ok_or_else(|| lexer.eof_err("file ends after 'Frame Time:'"))?;
    let frame_time = parse_f64_token(lexer, t, at, "Frame Time")?;
    if frame_time <= 0.0 || !(1.0 / frame_time).is_finite() {
        return Err(lexer.err(ErrorKind::BadNumber, at, format!("Frame Time must be positive, found {frame_time}")));
    }
    // Every value needs at least one digit and one separator: a cheap, exact bound on what can follow.
    let remaining = (lexer.bytes.len() - lexer.pos) as u64;
    if values > remaining / 2 + 1 {
        return Err(lexer.err(
            ErrorKind::BadNumber,
            frames_at,
            format!("declares {declared} frames × {channels} channels = {values} values, but only {remaining} bytes follow"),
        ));
    }
    Ok((declared as usize, frame_time))
}

fn expect(lexer: &mut Lexer, want: &[u8], context: &str) -> Result<(), DecodeError> {
    match lexer.next() {
        Some((t, _)) if t == want => Ok(()),
        Some((t, a)) => Err(lexer.err(ErrorKind::Syntax, a, format!("expected '{}' {context}, found '{}'", lossy(want), lossy(t)))),
        None => Err(lexer.eof_err(format!("file ends {context}"))),
    }
}

/// Reads the motion values frame by frame, turning each frame into local transforms at once, so the
/// raw values never exist as one big array.
fn parse_motion(
    lexer: &mut Lexer,
    frames: usize,
    frame_time: f64,
    layout: &ChannelLayout,
    skeleton: &Skeleton,
    strict: bool,
    warnings: &mut Vec<String>,
) -> Result<Motion, DecodeError> {
    let joints = skeleton.len();
    let offsets: Vec<Vec3> = skeleton.joints.iter().map(|j| Vec3::new(j.offset[0] as f32, j.offset[1] as f32, j.offset[2] as f32)).collect();
    let mut translations = Vec::with_capacity(frames * joints);
    let mut rotations = Vec::with_capacity(frames * joints);
    let stride = layout.channel_count;
    let mut frame = vec![0.0f32; stride];
    let rotations_per_frame = layout.rotation_channels.len();
    let mut half_angles = vec![0.0f32; rotations_per_frame];
    let mut sines = vec![0.0f32; rotations_per_frame];
    let mut cosines = vec![0.0f32; rotations_per_frame];
    let b = lexer.bytes;
    let mut i = lexer.pos;
    'frames: for f in 0..frames {
        for (c, slot) in frame.iter_mut().enumerate() {
            while i < b.len() && is_space(b[i]) {
                i += 1;
            }
            match parse_number(b, i) {
                Some((v, end)) => {
                    *slot = v;
                    i = end;
                }
                None if i >= b.len() && f + 1 == frames && !strict => {
                    warnings.push(format!(
                        "declares {frames} frames but the file ends inside the last one ({c} of its {stride} values present): kept the {f} whole frames"
                    ));
                    break 'frames;
                }
                None if i >= b.len() => {
                    let got = f * stride + c;
                    return Err(lexer.err(
                        ErrorKind::BadNumber,
                        lexer.last_content(),
                        format!("file ends after {got} of {} motion values (in frame {f} of {frames}); fewer values than declared", frames * stride),
                    ));
                }
                None => {
                    let mut end = i;
                    while end < b.len() && !is_space(b[end]) {
                        end += 1;
                    }
                    return Err(lexer.err(
                        ErrorKind::BadNumber,
                        i,
                        format!(
                            "expected a finite number for frame {f}, channel {c} ({}), found '{}'",
                            channel_owner(skeleton, c),
                            lossy(&b[i..end])
                        ),
                    ));
                }
            }
        }
        for (half, &(v, _)) in half_angles.iter_mut().zip(&layout.rotation_channels) {
            *half = frame[v as usize] * (std::f32::consts::PI / 360.0);
        }
        sin_cos_all(&half_angles, &mut sines, &mut cosines);
        for j in 0..joints {
            let mut t = offsets[j];
            for (axis, slot) in layout.position[j].iter().enumerate() {
                if let Some(v) = slot {
                    t[axis] = frame[*v as usize];
                }
            }
            let (start, end) = layout.rotation_span[j];
            let mut q = Quat::IDENTITY;
            for k in start as usize..end as usize {
                q = then_about(q, layout.rotation_channels[k].1, sines[k], cosines[k]);
            }
            translations.push(t);
            rotations.push(q);
        }
    }
    lexer.pos = i;
    let mut extra_numbers = 0usize;
    let mut extra_text = false;
    while let Some((t, _)) = lexer.next() {
        if parse_number(t, 0).is_some() {
            extra_numbers += 1;
        } else {
            extra_text = true;
            break;
        }
    }
    if extra_numbers > 0 {
        warnings.push(format!("{extra_numbers} values after the last declared frame were ignored"));
    }
    if extra_text {
        warnings.push("text after the motion data was ignored".to_string());
    }
    Ok(Motion { fps: 1.0 / frame_time, joint_count: joints, translations, rotations, scales: Vec::new() })
}

/// "joint Name, Zrotation" for the value at `channel` within a frame, for error messages.
fn channel_owner(skeleton: &Skeleton, mut channel: usize) -> String {
    for joint in &skeleton.joints {
        if channel < joint.channels.len() {
            return format!("joint '{}', {}", joint.name, joint.channels[channel].name());
        }
        channel -= joint.channels.len();
    }
    "unknown joint".to_string()
}

const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16, 1e17, 1e18, 1e19, 1e20,
    1e21, 1e22,
];

const NEG_POW10: [f64; 23] = [
    1e0, 1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12, 1e-13, 1e-14, 1e-15, 1e-16, 1e-17,
    1e-18, 1e-19, 1e-20, 1e-21, 1e-22,
];

const POW10_U64: [u64; 20] = {
    let mut t = [1u64; 20];
    let mut k = 1;
    while k < 20 {
        t[k] = t[k - 1] * 10;
        k += 1;
    }
    t
};

/// Reads the ASCII digits starting at `i`: (their value, wrapping past 19 digits; how many; end).
///
/// Eight bytes at a time where the buffer allows (SWAR): the length of a digit run is found with
/// bit tricks rather than a branch per byte, because number lengths vary and mispredicted loop
/// exits were the decoder's largest cost.
#[inline(always)]
fn digit_run(b: &[u8], mut i: usize) -> (u64, usize, usize) {
    let start = i;
    let mut value: u64 = 0;
    while let Some(chunk) = b.get(i..i + 8) {
        let mut word = [0u8; 8];
        word.copy_from_slice(chunk);
        let x = u64::from_le_bytes(word);
        // High bit of each byte set where the byte is not '0'..='9' (see the module tests).
        let non_digit = (x.wrapping_sub(0x3030_3030_3030_3030) | x.wrapping_add(0x4646_4646_4646_4646)) & 0x8080_8080_8080_8080;
        let n = (non_digit.trailing_zeros() / 8) as usize;
        if n == 0 {
            return (value, i - start, i);
        }
        // Keep the n digits as the last n of an 8-digit number, padding with '0' in front.
        let padded = if n == 8 { x } else { (x << (8 * (8 - n))) | (0x3030_3030_3030_3030u64 >> (8 * n)) };
        value = value.wrapping_mul(POW10_U64[n]).wrapping_add(eight_digits(padded));
        i += n;
        if n < 8 {
            return (value, i - start, i);
        }
    }
    while i < b.len() {
        let d = b[i].wrapping_sub(b'0');
        if d > 9 {
            break;
        }
        value = value.wrapping_mul(10).wrapping_add(d as u64);
        i += 1;
    }
    (value, i - start, i)
}

/// The value of eight ASCII digits, the first in the lowest byte.
#[inline(always)]
fn eight_digits(x: u64) -> u64 {
    let x = x.wrapping_sub(0x3030_3030_3030_3030);
    let x = x.wrapping_mul(10).wrapping_add(x >> 8);
    let lo = (x & 0x0000_00FF_0000_00FF).wrapping_mul(100 + (1_000_000 << 32));
    let hi = ((x >> 16) & 0x0000_00FF_0000_00FF).wrapping_mul(1 + (10_000 << 32));
    lo.wrapping_add(hi) >> 32
}

/// Parses one decimal number starting at `start`, which must be followed by whitespace or the end.
///
/// A mantissa below 2^53 with |exponent| ≤ 22 takes the fast path (one f64 multiply, then rounding
/// to f32); anything longer falls back to the standard library. Returns `None` for anything that is
/// not a finite number.
#[inline]
fn parse_number(b: &[u8], start: usize) -> Option<(f32, usize)> {
    let mut i = start;
    let first = *b.get(i)?;
    let neg = first == b'-';
    if neg || first == b'+' {
        i += 1;
    }
    let (int_value, int_digits, end) = digit_run(b, i);
    let mut mantissa = int_value;
    let mut digits = int_digits;
    i = end;
    let mut fraction = 0usize;
    if i < b.len() && b[i] == b'.' {
        let (frac_value, frac_digits, end) = digit_run(b, i + 1);
        mantissa = mantissa.wrapping_mul(POW10_U64[frac_digits.min(19)]).wrapping_add(frac_value);
        fraction = frac_digits;
        digits += frac_digits;
        i = end;
    }
    if digits == 0 {
        return None;
    }
    let mut exponent = -(fraction.min(100_000) as i64);
    if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
        i += 1;
        let eneg = match b.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let exp_start = i;
        let mut e: i64 = 0;
        while i < b.len() {
            let d = b[i].wrapping_sub(b'0');
            if d > 9 {
                break;
            }
            e = (e * 10 + d as i64).min(100_000);
            i += 1;
        }
        if i == exp_start {
            return None;
        }
        exponent += if eneg { -e } else { e };
    }
    if i < b.len() && !is_space(b[i]) {
        return None;
    }
    // 19 digits cannot overflow u64; beyond that the wrapped mantissa is garbage, so fall back.
    let value = if digits <= 19 && mantissa < (1 << 53) && exponent.abs() <= 22 {
        let m = mantissa as f64;
        // A multiply by 10^-k instead of a divide (the divide's latency was the hottest spot); its
        // error is one f64 ulp, far below the f32 rounding that follows.
        let v = if exponent < 0 { m * NEG_POW10[(-exponent) as usize] } else { m * POW10[exponent as usize] };
        if neg {
            -v
        } else {
            v
        }
    } else {
        std::str::from_utf8(&b[start..i]).ok()?.parse::<f64>().ok()?
    };
    let v = value as f32;
    v.is_finite().then_some((v, i))
}

/// sin and cos of `x` radians, within 2e-7 of the exact values for |x| < 1e5.
///
/// libm's `sinf` and `cosf` dominate decoding time otherwise; this is a reduction (in f64) to
/// [-π/4, π/4] and two minimax polynomials. The quadrant is applied by selects, not a branch: the
/// quadrant of a joint angle is as good as random, and a `match` on it mispredicted often.
#[inline(always)]
fn sin_cos_in_range(x: f32) -> (f32, f32) {
    let scaled = x * std::f32::consts::FRAC_2_PI;
    // A truncating cast rounds without a libm call (`f32::round` is one on baseline x86-64).
    let k = (scaled + if scaled >= 0.0 { 0.5 } else { -0.5 }) as i32;
    let r = (x as f64 - k as f64 * std::f64::consts::FRAC_PI_2) as f32;
    let r2 = r * r;
    let s = r + r * r2 * (-1.666_665_5e-1 + r2 * (8.332_161e-3 + r2 * -1.951_529_6e-4));
    let c = 1.0 - 0.5 * r2 + r2 * r2 * (4.166_664_6e-2 + r2 * (-1.388_731_6e-3 + r2 * 2.443_315_7e-5));
    // Quadrants 0..3 give (s, c), (c, -s), (-s, -c), (-c, s).
    let (s1, c1) = if k & 1 != 0 { (c, s) } else { (s, c) };
    (if k & 2 != 0 { -s1 } else { s1 }, if k.wrapping_add(1) & 2 != 0 { -c1 } else { c1 })
}

/// True when [`sin_cos_in_range`] holds its accuracy for `x` (false for NaN and infinities).
#[inline(always)]
fn in_polynomial_range(x: f32) -> bool {
    x.abs() < 1.0e5
}

/// sin and cos of `x` radians ([`sin_cos_in_range`], and the standard library beyond |x| < 1e5).
#[cfg(test)]
fn sin_cos(x: f32) -> (f32, f32) {
    if !in_polynomial_range(x) {
        return x.sin_cos();
    }
    sin_cos_in_range(x)
}

/// sin and cos of every angle in `x` (radians): [`sin_cos_in_range`] over a frame's rotation
/// channels in one branch-free loop, then the standard library for the rare angle beyond 1e5.
fn sin_cos_all(x: &[f32], sines: &mut [f32], cosines: &mut [f32]) {
    let mut wild = false;
    for ((&x, s), c) in x.iter().zip(sines.iter_mut()).zip(cosines.iter_mut()) {
        (*s, *c) = sin_cos_in_range(x);
        wild |= !in_polynomial_range(x);
    }
    if wild {
        for ((&x, s), c) in x.iter().zip(sines).zip(cosines) {
            if !in_polynomial_range(x) {
                (*s, *c) = x.sin_cos();
            }
        }
    }
}

/// `q` followed by a rotation about one axis (0 = x, 1 = y, 2 = z) whose half-angle has sine `s`
/// and cosine `c`: `q * (s·axis + c)`, with the zero terms of the general product left out. The
/// terms kept are the general product's, so the result is the same.
#[inline(always)]
fn then_about(q: Quat, axis: u8, s: f32, c: f32) -> Quat {
    let [x, y, z, w] = q.to_array();
    match axis {
        0 => Quat::from_xyzw(x * c + w * s, y * c + z * s, z * c - y * s, w * c - x * s),
        1 => Quat::from_xyzw(x * c - z * s, y * c + w * s, z * c + x * s, w * c - y * s),
        _ => Quat::from_xyzw(x * c + y * s, y * c - x * s, z * c + w * s, w * c - z * s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_in_every_spelling() {
        for (text, want) in [
            ("1e-5", 1e-5f32),
            ("+3.2", 3.2),
            (".5", 0.5),
            ("-.5", -0.5),
            ("-0", 0.0),
            ("12345678901234567890", 1.234_567_9e19),
            ("0.0000000000000000000000001", 1e-25),
            ("3.", 3.0),
            ("-5.4029", -5.4029),
        ] {
            let (v, end) = parse_number(text.as_bytes(), 0).unwrap_or_else(|| panic!("{text} did not parse"));
            assert_eq!(end, text.len());
            assert!((v - want).abs() <= want.abs() * 1e-6, "{text}: {v} != {want}");
        }
        for bad in ["nan", "NaN", "inf", "-", ".", "1e", "1.2.3", "12abc", "1e99999", "--1"] {
            assert!(parse_number(bad.as_bytes(), 0).is_none(), "{bad} should be rejected");
        }
    }

    #[test]
    fn digit_runs_of_every_length() {
        for text in ["", "7", "12", "123", "1234", "12345", "123456", "1234567", "12345678", "123456789", "1234567890123456789"] {
            for tail in ["", " ", ".5 ", "x", "/", ":", "\u{ff}"] {
                let s = format!("{text}{tail}pad-pad-pad");
                let (v, n, end) = digit_run(s.as_bytes(), 0);
                assert_eq!(n, text.len(), "{s:?}");
                assert_eq!(end, text.len());
                assert_eq!(v, text.parse::<u64>().unwrap_or(0), "{s:?}");
            }
        }
        // Every byte value after one digit: only '0'..='9' extend the run.
        for c in 0u8..=255 {
            let buf = [b'5', c, b' ', b' ', b' ', b' ', b' ', b' ', b' ', b' '];
            let (_, n, _) = digit_run(&buf, 0);
            assert_eq!(n, if c.is_ascii_digit() { 2 } else { 1 }, "byte {c:#x}");
        }
    }

    #[test]
    fn one_axis_products_equal_the_general_product() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0
        };
        for _ in 0..20_000 {
            let q = Quat::from_xyzw(next(), next(), next(), next());
            let degrees = next() * 400.0;
            let (s, c) = sin_cos(degrees * (std::f32::consts::PI / 360.0));
            for (axis, factor) in [Quat::from_xyzw(s, 0.0, 0.0, c), Quat::from_xyzw(0.0, s, 0.0, c), Quat::from_xyzw(0.0, 0.0, s, c)].into_iter().enumerate() {
                // `==` on the components: the same values, a zero's sign aside.
                assert_eq!(then_about(q, axis as u8, s, c).to_array(), (q * factor).to_array(), "{q:?}, axis {axis}, {degrees}°");
            }
        }
    }

    #[test]
    fn sin_cos_of_a_slice_is_sin_cos_of_each() {
        let angles: Vec<f32> = (0..5000).map(|k| (k as f32 - 2500.0) * 0.37).chain([1e6, -3e7, f32::NAN, f32::INFINITY, 0.0, -0.0]).collect();
        let (mut s, mut c) = (vec![0.0; angles.len()], vec![0.0; angles.len()]);
        sin_cos_all(&angles, &mut s, &mut c);
        for (k, &x) in angles.iter().enumerate() {
            let (rs, rc) = sin_cos(x);
            assert_eq!((s[k].to_bits(), c[k].to_bits()), (rs.to_bits(), rc.to_bits()), "x = {x}");
        }
    }

    #[test]
    fn fast_sin_cos_matches_std() {
        let mut x = -800.0f32;
        while x < 800.0 {
            let (s, c) = sin_cos(x);
            let (rs, rc) = x.sin_cos();
            assert!((s - rs).abs() < 2e-6 && (c - rc).abs() < 2e-6, "x = {x}");
            x += 0.0137;
        }
    }
}
