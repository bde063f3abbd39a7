//! Sampling: each channel's keyframes as a track, sampled on the take's frame grid into a
//! [`Motion`].

use super::accessors::*;
use super::*;

// ---------------------------------------------------------------------------------------------
// Sampling

/// One channel's keyframes, ready to sample.
pub(super) struct Track {
    times: Vec<f32>,
    /// One value per key, or (in-tangent, value, out-tangent) per key for CUBICSPLINE.
    values: Vec<Vec4>,
    interpolation: Interpolation,
    rotation: bool,
}

impl Track {
    fn sample(&self, t: f64) -> Vec4 {
        let cubic = self.interpolation == Interpolation::CubicSpline;
        let key = |k: usize| self.values[if cubic { 3 * k + 1 } else { k }];
        let n = self.times.len();
        let first = self.times[0] as f64;
        let last = self.times[n - 1] as f64;
        if t < first {
            return key(0);
        }
        if t >= last {
            return key(n - 1);
        }
        // first <= t < last, so 1 <= partition_point <= n - 1 and times[k] < times[k + 1].
        let k = self.times.partition_point(|&x| (x as f64) <= t) - 1;
        let (t0, t1) = (self.times[k] as f64, self.times[k + 1] as f64);
        let dt = t1 - t0;
        let u = ((t - t0) / dt).clamp(0.0, 1.0) as f32;
        let v = match self.interpolation {
            Interpolation::Step => return key(k),
            Interpolation::Linear if self.rotation => slerp(key(k), key(k + 1), u),
            Interpolation::Linear => key(k).lerp(key(k + 1), u),
            Interpolation::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let dt = dt as f32;
                let v0 = self.values[3 * k + 1];
                let out0 = self.values[3 * k + 2];
                let in1 = self.values[3 * k + 3];
                let v1 = self.values[3 * k + 4];
                v0 * (2.0 * u3 - 3.0 * u2 + 1.0)
                    + out0 * (dt * (u3 - 2.0 * u2 + u))
                    + v1 * (3.0 * u2 - 2.0 * u3)
                    + in1 * (dt * (u3 - u2))
            }
        };
        if self.rotation {
            Vec4::from(unit_quat(v))
        } else {
            v
        }
    }
}

/// Spherical interpolation of two unit quaternions along the shorter arc.
pub(super) fn slerp(a: Vec4, b: Vec4, u: f32) -> Vec4 {
    let mut b = b;
    let mut d = a.dot(b);
    if d < 0.0 {
        b = -b;
        d = -d;
    }
    if d > 0.9995 {
        return a.lerp(b, u);
    }
    let theta = d.min(1.0).acos();
    let sin = theta.sin();
    a * (((1.0 - u) * theta).sin() / sin) + b * ((u * theta).sin() / sin)
}

pub(super) fn read_times(sampler: &gltf::animation::Sampler, buffers: &Buffers, limits: &Limits, what: &str) -> Result<Vec<f32>, DecodeError> {
    let input = sampler.input();
    if input.data_type() != DataType::F32 {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("{what}: keyframe times (accessor {}) are {:?}, not FLOAT", input.index(), input.data_type()),
        ));
    }
    let times = read_accessor(&input, 1, false, buffers, limits, what)?;
    if let Some(k) = times.windows(2).position(|w| w[1] < w[0]) {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("{what}: keyframe times decrease at key {} ({} after {})", k + 1, times[k + 1], times[k]),
        ));
    }
    Ok(times)
}

pub(super) fn read_track(
    times: Vec<f32>,
    sampler: &gltf::animation::Sampler,
    rotation: bool,
    buffers: &Buffers,
    limits: &Limits,
    what: &str,
    warnings: &mut Vec<String>,
) -> Result<Track, DecodeError> {
    let interpolation = sampler.interpolation();
    let dims = if rotation { 4 } else { 3 };
    let per_key = if interpolation == Interpolation::CubicSpline { 3 } else { 1 };
    let want = times.len().saturating_mul(per_key);
    let raw = read_accessor(&sampler.output(), dims, rotation, buffers, limits, what)?;
    let have = raw.len() / dims;
    if have < want {
        return Err(DecodeError::new(
            ErrorKind::BadNumber,
            format!("{what}: {have} output values for {} keyframes ({interpolation:?} needs {want})", times.len()),
        ));
    }
    if have > want {
        warnings.push(format!("{what}: {} output values beyond the {want} its keyframes use were ignored", have - want));
    }
    let mut values: Vec<Vec4> = raw
        .chunks_exact(dims)
        .take(want)
        .map(|c| match *c {
            [x, y, z, w] => Vec4::new(x, y, z, w),
            [x, y, z] => Vec4::new(x, y, z, 0.0),
            _ => Vec4::ZERO,
        })
        .collect();
    if rotation && per_key == 1 {
        // Slerp expects unit inputs; spline tangents must stay as written.
        for v in &mut values {
            *v = Vec4::from(unit_quat(*v));
        }
    }
    Ok(Track { times, values, interpolation, rotation })
}

pub(super) fn sample_animation(
    anim: &gltf::Animation,
    clip: &str,
    rig: &Rig,
    buffers: &Buffers,
    options: &DecodeOptions,
    warnings: &mut Vec<String>,
) -> Result<Motion, DecodeError> {
    let limits = &options.limits;
    let fps = options.gltf_fps;
    // Per slot: translation, rotation, scale tracks.
    let mut tracks: Vec<[Option<Track>; 3]> = (0..rig.slot_rest.len()).map(|_| [None, None, None]).collect();
    let (mut t_min, mut t_max) = (f64::INFINITY, f64::NEG_INFINITY);
    let (mut weights, mut outside, mut duplicate, mut empty) = (0usize, 0usize, 0usize, 0usize);
    for channel in anim.channels() {
        let what = format!("animation '{clip}' channel {}", channel.index());
        let sampler = channel.sampler();
        let times = read_times(&sampler, buffers, limits, &what)?;
        let (Some(&first), Some(&last)) = (times.first(), times.last()) else {
            empty += 1;
            continue;
        };
        t_min = t_min.min(first as f64);
        t_max = t_max.max(last as f64);
        let property = channel.target().property();
        let component = match property {
            Property::Translation => 0,
            Property::Rotation => 1,
            Property::Scale => 2,
            Property::MorphTargetWeights => {
                weights += 1;
                continue;
            }
        };
        let Some(&slot) = rig.slot_of.get(&channel.target().node().index()) else {
            outside += 1;
            continue;
        };
        let Some(entry) = tracks.get_mut(slot).and_then(|t| t.get_mut(component)) else {
            return Err(internal("track slot out of range"));
        };
        if entry.is_some() {
            duplicate += 1;
            continue;
        }
        *entry = Some(read_track(times, &sampler, component == 1, buffers, limits, &what, warnings)?);
    }
    if weights > 0 {
        warnings.push(format!("{weights} morph-target weight channel(s) ignored"));
    }
    if outside > 0 {
        warnings.push(format!("{outside} channel(s) on nodes outside skin {} ignored", rig.skin_name));
    }
    if duplicate > 0 {
        warnings.push(format!("{duplicate} channel(s) repeating a node's property ignored (first one kept)"));
    }
    if empty > 0 {
        warnings.push(format!("{empty} channel(s) without keyframes ignored"));
    }
    if t_min > t_max {
        warnings.push("no channel has keyframes; the take is the rest pose".to_string());
        t_min = 0.0;
        t_max = 0.0;
    }

    // Keyframe times are f32: a clip authored as 10/3 s is stored as 3.3333333 s, a few
    // millionths of a frame short of 100 frames at 30 fps. The slack covers that rounding.
    let slack = 1e-6 + fps * (t_min.abs() + t_max.abs()) * f32::EPSILON as f64;
    let span = ((t_max - t_min) * fps + slack).floor();
    // Written so that a NaN span is refused too.
    if span.is_nan() || span >= limits.max_frames as f64 {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!(
                "animation '{clip}' spans {:.3} s from {t_min} s: more than {} frames at {fps} fps",
                t_max - t_min,
                limits.max_frames
            ),
        ));
    }
    let frames = span as usize + 1;
    let joint_count = rig.skeleton.len();
    let cells = (frames as u64).saturating_mul(joint_count as u64);
    if cells > limits.max_values {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("animation '{clip}': {frames} frames × {joint_count} joints exceeds the limit of {} values", limits.max_values),
        ));
    }

    let mut translations = Vec::with_capacity(cells as usize);
    let mut rotations = Vec::with_capacity(cells as usize);
    let mut scales = Vec::with_capacity(cells as usize);
    let mut any_scale = false;
    let mut pose = rig.slot_rest.clone();
    for f in 0..frames {
        let t = t_min + f as f64 / fps;
        for ((slot, rest), [tt, tr, ts]) in pose.iter_mut().zip(&rig.slot_rest).zip(&tracks) {
            *slot = *rest;
            if let Some(track) = tt {
                slot.t = track.sample(t).truncate();
            }
            if let Some(track) = tr {
                slot.r = Quat::from_vec4(track.sample(t));
            }
            if let Some(track) = ts {
                slot.s = track.sample(t).truncate();
            }
        }
        for (&own, chain) in rig.joint_slot.iter().zip(&rig.chain) {
            let mut local = pose[own];
            for &c in chain.iter().rev() {
                local = pose[c].then(&local);
            }
            any_scale |= (local.s - Vec3::ONE).abs().max_element() > UNIT_SCALE_TOLERANCE;
            translations.push(local.t);
            rotations.push(local.r);
            scales.push(local.s);
        }
    }
    if !any_scale {
        scales = Vec::new();
    }
    Ok(Motion { fps, joint_count, translations, rotations, scales })
}
