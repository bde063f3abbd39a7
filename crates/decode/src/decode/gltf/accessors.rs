//! Buffer bytes: loading the buffers an animation reads, and reading accessors from them, every
//! offset, stride and count checked against the limits and the bytes present first.

use super::*;

// ---------------------------------------------------------------------------------------------
// Buffers

/// Buffer bytes by buffer index; `None` for buffers no animation reads.
pub(super) struct Buffers<'a> {
    data: Vec<Option<Cow<'a, [u8]>>>,
}

impl Buffers<'_> {
    /// The bytes of one buffer view, bounds-checked.
    fn view(&self, view: &gltf::buffer::View) -> Result<&[u8], DecodeError> {
        let b = view.buffer().index();
        let data = self
            .data
            .get(b)
            .and_then(|d| d.as_deref())
            .ok_or_else(|| internal("buffer read without being loaded"))?;
        let start = view.offset();
        let end = start.checked_add(view.length());
        end.and_then(|end| data.get(start..end)).ok_or_else(|| {
            DecodeError::new(
                ErrorKind::BadNumber,
                format!(
                    "buffer view {} (offset {start}, length {}) runs past the {} bytes of buffer {b}",
                    view.index(),
                    view.length(),
                    data.len()
                ),
            )
        })
    }
}

/// Loads the buffers that animation samplers read, and only those.
pub(super) fn load_buffers<'a>(
    doc: &gltf::Document,
    path: Option<&Path>,
    blob: Option<&'a [u8]>,
    limits: &Limits,
) -> Result<Buffers<'a>, DecodeError> {
    let mut needed = vec![false; doc.buffers().len()];
    let mut need_view = |view: Option<gltf::buffer::View>| {
        if let Some(flag) = view.and_then(|v| needed.get_mut(v.buffer().index())) {
            *flag = true;
        }
    };
    for anim in doc.animations() {
        for channel in anim.channels() {
            let sampler = channel.sampler();
            let mut accessors = vec![sampler.input()];
            if channel.target().property() != Property::MorphTargetWeights {
                accessors.push(sampler.output());
            }
            for acc in accessors {
                need_view(acc.view());
                if let Some(sparse) = acc.sparse() {
                    need_view(Some(sparse.indices().view()));
                    need_view(Some(sparse.values().view()));
                }
            }
        }
    }

    let base = path.map(|p| p.parent().unwrap_or_else(|| Path::new("")));
    let mut data = Vec::with_capacity(needed.len());
    for (buffer, needed) in doc.buffers().zip(needed) {
        data.push(if needed { Some(load_buffer(&buffer, base, blob, limits)?) } else { None });
    }
    Ok(Buffers { data })
}

pub(super) fn load_buffer<'a>(
    buffer: &gltf::Buffer,
    base: Option<&Path>,
    blob: Option<&'a [u8]>,
    limits: &Limits,
) -> Result<Cow<'a, [u8]>, DecodeError> {
    let i = buffer.index();
    let declared = buffer.length() as u64;
    if declared > limits.max_buffer_bytes.min(limits.max_file_bytes) {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("buffer {i} declares {declared} bytes; the limit is {} (max_buffer_bytes)", limits.max_buffer_bytes.min(limits.max_file_bytes)),
        ));
    }
    let data: Cow<'a, [u8]> = match buffer.source() {
        gltf::buffer::Source::Bin => match blob {
            Some(blob) if i == 0 => Cow::Borrowed(blob),
            _ => {
                return Err(DecodeError::new(
                    ErrorKind::Syntax,
                    format!("buffer {i} has no uri and is not the GLB BIN chunk"),
                ))
            }
        },
        gltf::buffer::Source::Uri(uri) if uri.starts_with("data:") => {
            if !uri.contains(";base64,") {
                return Err(DecodeError::new(ErrorKind::Unsupported, format!("buffer {i}: data URI is not base64")));
            }
            // The decoded size is bounded by the URI's length, which is bounded by the file.
            let decoded = gltf::buffer::Data::from_source(gltf::buffer::Source::Uri(uri), None)
                .map_err(|e| DecodeError::new(ErrorKind::Syntax, format!("buffer {i}: bad base64 data URI: {e}")))?;
            Cow::Owned(decoded.0)
        }
        gltf::buffer::Source::Uri(uri) => match base {
            Some(base) => Cow::Owned(read_external(i, uri, base, limits)?),
            None => {
                return Err(DecodeError::new(
                    ErrorKind::Unsupported,
                    format!("buffer {i}: external file {uri:?} of a glTF inside an archive is not read; embed the buffers or pack the file as GLB"),
                ))
            }
        },
    };
    if (data.len() as u64) < declared {
        return Err(DecodeError::new(
            ErrorKind::BadNumber,
            format!("buffer {i} holds {} bytes but declares {declared}", data.len()),
        ));
    }
    Ok(data)
}

pub(super) fn read_external(i: usize, uri: &str, base: &Path, limits: &Limits) -> Result<Vec<u8>, DecodeError> {
    let scheme_end = uri.find([':', '/', '?', '#']);
    if uri.starts_with('/') || uri.starts_with('\\') || scheme_end.is_some_and(|at| uri[at..].starts_with(':')) {
        return Err(DecodeError::new(
            ErrorKind::Unsupported,
            format!("buffer {i}: only data: URIs and relative paths are read, not {uri:?}"),
        ));
    }
    let relative = uri.split(['?', '#']).next().unwrap_or(uri);
    let relative = percent_decode(relative)
        .ok_or_else(|| DecodeError::new(ErrorKind::Syntax, format!("buffer {i}: malformed URI {uri:?}")))?;
    let file: PathBuf = base.join(relative);
    let io = |e: std::io::Error| DecodeError::new(ErrorKind::Io, format!("buffer {i}: {}: {e}", file.display()));
    let meta = std::fs::metadata(&file).map_err(io)?;
    if !meta.is_file() {
        return Err(DecodeError::new(ErrorKind::Io, format!("buffer {i}: {} is not a regular file", file.display())));
    }
    if meta.len() > limits.max_file_bytes {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("buffer {i}: {} has {} bytes; the limit is {}", file.display(), meta.len(), limits.max_file_bytes),
        ));
    }
    std::fs::read(&file).map_err(io)
}

pub(super) fn percent_decode(s: &str) -> Option<String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while let Some(&b) = bytes.get(i) {
        if b == b'%' {
            let hex = |k: usize| bytes.get(k).and_then(|c| (*c as char).to_digit(16));
            out.push((hex(i + 1)? * 16 + hex(i + 2)?) as u8);
            i += 3;
        } else {
            out.push(b);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

// ---------------------------------------------------------------------------------------------
// Accessors

/// Reads an accessor of `dims` components per element into a flat `f32` vector.
///
/// Integer components are normalized when the accessor says so, or always when `normalize` is
/// set (rotations); otherwise they are read as plain numbers (`KHR_mesh_quantization`).
pub(super) fn read_accessor(
    acc: &gltf::Accessor,
    dims: usize,
    normalize: bool,
    buffers: &Buffers,
    limits: &Limits,
    what: &str,
) -> Result<Vec<f32>, DecodeError> {
    let index = acc.index();
    let have_dims = match acc.dimensions() {
        Dimensions::Scalar => 1,
        Dimensions::Vec2 => 2,
        Dimensions::Vec3 => 3,
        Dimensions::Vec4 => 4,
        _ => 0,
    };
    if have_dims != dims {
        return Err(DecodeError::new(
            ErrorKind::Syntax,
            format!("{what}: accessor {index} is {:?}, expected {dims} components", acc.dimensions()),
        ));
    }
    let count = acc.count();
    if count as u64 > limits.max_accessor_count {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("{what}: accessor {index} declares {count} elements; the limit is {} (max_accessor_count)", limits.max_accessor_count),
        ));
    }
    let values = (count as u64).saturating_mul(dims as u64);
    if values > limits.max_values {
        return Err(DecodeError::new(
            ErrorKind::Limit,
            format!("{what}: accessor {index} declares {count} × {dims} values; the limit is {}", limits.max_values),
        ));
    }
    let dtype = acc.data_type();
    let comp = match dtype {
        DataType::I8 | DataType::U8 => 1,
        DataType::I16 | DataType::U16 => 2,
        DataType::F32 => 4,
        DataType::U32 => {
            return Err(DecodeError::new(
                ErrorKind::Syntax,
                format!("{what}: accessor {index} has 32-bit integer components, not allowed in animations"),
            ))
        }
    };
    let elem = comp * dims;
    let normalized = normalize || acc.normalized();
    let short = |needed: usize, have: usize, view: usize| {
        DecodeError::new(
            ErrorKind::BadNumber,
            format!("{what}: accessor {index} needs {needed} bytes of buffer view {view}, which has {have}"),
        )
    };

    let mut out = match acc.view() {
        Some(view) => {
            let src = buffers.view(&view)?;
            let stride = view.stride().unwrap_or(elem);
            if stride < elem {
                return Err(DecodeError::new(
                    ErrorKind::Syntax,
                    format!("{what}: buffer view {} has stride {stride}, smaller than the {elem}-byte element", view.index()),
                ));
            }
            let start = acc.offset();
            let end = match count.checked_sub(1) {
                None => start,
                Some(last) => last
                    .checked_mul(stride)
                    .and_then(|n| n.checked_add(elem))
                    .and_then(|n| n.checked_add(start))
                    .ok_or_else(|| short(usize::MAX, src.len(), view.index()))?,
            };
            let bytes = src.get(start..end).ok_or_else(|| short(end, src.len(), view.index()))?;
            let mut out = Vec::with_capacity(count * dims);
            for k in 0..count {
                let at = k * stride;
                let item = bytes.get(at..at + elem).ok_or_else(|| short(end, src.len(), view.index()))?;
                out.extend(item.chunks_exact(comp).map(|c| component(c, dtype, normalized)));
            }
            out
        }
        // Allowed only with sparse values (validation checks): the base is all zeros.
        None => vec![0.0; count * dims],
    };

    if let Some(sparse) = acc.sparse() {
        let n = sparse.count();
        if n > count {
            return Err(DecodeError::new(
                ErrorKind::Syntax,
                format!("{what}: accessor {index} has {n} sparse values for {count} elements"),
            ));
        }
        let indices = sparse.indices();
        let index_size = indices.index_type().size();
        let iview = indices.view();
        let ibytes = buffers.view(&iview)?;
        let vview = sparse.values().view();
        let vbytes = buffers.view(&vview)?;
        let ispan = n.checked_mul(index_size).and_then(|s| s.checked_add(indices.offset()));
        let ibytes = ispan
            .and_then(|end| ibytes.get(indices.offset()..end))
            .ok_or_else(|| short(ispan.unwrap_or(usize::MAX), ibytes.len(), iview.index()))?;
        let voff = sparse.values().offset();
        let vspan = n.checked_mul(elem).and_then(|s| s.checked_add(voff));
        let vbytes = vspan
            .and_then(|end| vbytes.get(voff..end))
            .ok_or_else(|| short(vspan.unwrap_or(usize::MAX), vbytes.len(), vview.index()))?;
        for (ib, vb) in ibytes.chunks_exact(index_size).zip(vbytes.chunks_exact(elem)) {
            let target = match *ib {
                [a] => a as usize,
                [a, b] => u16::from_le_bytes([a, b]) as usize,
                [a, b, c, d] => u32::from_le_bytes([a, b, c, d]) as usize,
                _ => usize::MAX,
            };
            let slot = target
                .checked_mul(dims)
                .and_then(|at| out.get_mut(at..at + dims))
                .ok_or_else(|| {
                    DecodeError::new(
                        ErrorKind::Syntax,
                        format!("{what}: accessor {index} has sparse index {target} for {count} elements"),
                    )
                })?;
            for (dst, c) in slot.iter_mut().zip(vb.chunks_exact(comp)) {
                *dst = component(c, dtype, normalized);
            }
        }
    }

    if let Some(bad) = out.iter().position(|v| !v.is_finite()) {
        return Err(DecodeError::new(
            ErrorKind::BadNumber,
            format!("{what}: accessor {index} element {} is not a finite number", bad / dims),
        ));
    }
    Ok(out)
}

/// One component from its little-endian bytes (`c.len()` is the component size).
pub(super) fn component(c: &[u8], dtype: DataType, normalized: bool) -> f32 {
    match (dtype, c) {
        (DataType::F32, &[a, b, x, y]) => f32::from_le_bytes([a, b, x, y]),
        (DataType::I8, &[a]) => {
            let v = a as i8 as f32;
            if normalized { (v / 127.0).max(-1.0) } else { v }
        }
        (DataType::U8, &[a]) => {
            let v = a as f32;
            if normalized { v / 255.0 } else { v }
        }
        (DataType::I16, &[a, b]) => {
            let v = i16::from_le_bytes([a, b]) as f32;
            if normalized { (v / 32767.0).max(-1.0) } else { v }
        }
        (DataType::U16, &[a, b]) => {
            let v = u16::from_le_bytes([a, b]) as f32;
            if normalized { v / 65535.0 } else { v }
        }
        _ => f32::NAN,
    }
}
