//! Rows of the tables `index` writes, and their conversion to Arrow batches.
//!
//! Column names here are checked against `schemas/<table>.toml` when a batch is built
//! ([`named_batch`]), so a column added to a schema file without code (or the reverse) fails
//! loudly instead of writing files that disagree with their documentation.

use std::sync::Arc;

use arrow_array::builder::{Float64Builder, Int32Builder, ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, Float32Array, Float64Array, Int32Array, Int64Array, ListArray, RecordBatch, StringArray};
use arrow_schema::{ArrowError, DataType, SchemaRef};

use super::schema::list_item;

/// Builds a batch from named columns, failing if names or order differ from the schema.
pub fn named_batch(schema: &SchemaRef, columns: Vec<(&str, ArrayRef)>) -> Result<RecordBatch, ArrowError> {
    let names: Vec<&str> = columns.iter().map(|(n, _)| *n).collect();
    let expected: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    if names != expected {
        return Err(ArrowError::SchemaError(format!("columns {names:?} do not match the schema's {expected:?}")));
    }
    RecordBatch::try_new(schema.clone(), columns.into_iter().map(|(_, a)| a).collect())
}

/// One row of `sequences`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SequenceRow {
    /// Stable take id.
    pub sequence_id: String,
    /// Path as crawled.
    pub source_path: String,
    /// The file's identity ([`crate::crawl::source_key`]).
    pub source_key: String,
    /// The ROOT it was found under.
    pub root: String,
    /// glTF animation name or empty.
    pub clip: String,
    /// 'bvh' or 'gltf'.
    pub format: String,
    /// The failure, if any: (stage, kind, message).
    pub error: Option<(String, String, String)>,
    /// Decoder warnings.
    pub warnings: Vec<String>,
    /// Frames in the take.
    pub frame_count: Option<i64>,
    /// Frames per second.
    pub fps: Option<f64>,
    /// Joints in the skeleton.
    pub joint_count: Option<i32>,
    /// Key into `skeletons`.
    pub skeleton_id: Option<String>,
    /// BLAKE3 of the file.
    pub content_hash: Option<String>,
    /// File size.
    pub bytes: i64,
    /// The canonical mapping and motion image of the take, when features ran.
    pub features: Option<FeatureColumns>,
    /// The run that wrote it.
    pub run_id: String,
}

/// The `sequences` columns the feature stage fills.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FeatureColumns {
    /// 'mapped' or 'unmapped'.
    pub status: String,
    /// Profile, 'heuristic' or 'override'.
    pub method: Option<String>,
    /// 0..1 ranking of the mapping.
    pub confidence: Option<f32>,
    /// Notes, or why the take is unmapped.
    pub notes: Vec<String>,
    /// Image parameters, when mapped.
    pub image: Option<ImageColumns>,
}

/// How one take's motion image was made.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageColumns {
    /// Rows H.
    pub height: i32,
    /// 'root', 'body' or 'heading'.
    pub frame: String,
    /// The exact scaling.
    pub scaling: crate::features::ImageScaling,
    /// Mean leg length in file units.
    pub leg_length: f64,
}

fn strings<'a>(values: impl Iterator<Item = Option<&'a str>>) -> ArrayRef {
    Arc::new(values.collect::<StringArray>())
}

/// Converts `sequences` rows to a batch.
pub fn sequences_batch(schema: &SchemaRef, rows: &[SequenceRow]) -> Result<RecordBatch, ArrowError> {
    let mut warnings = ListBuilder::new(StringBuilder::new()).with_field(Arc::new(list_item(DataType::Utf8)));
    for r in rows {
        for w in &r.warnings {
            warnings.values().append_value(w);
        }
        warnings.append(true);
    }
    let features: Vec<Option<&FeatureColumns>> = rows.iter().map(|r| r.features.as_ref()).collect();
    let images: Vec<Option<&ImageColumns>> = features.iter().map(|f| f.and_then(|f| f.image.as_ref())).collect();
    let mut notes = ListBuilder::new(StringBuilder::new()).with_field(Arc::new(list_item(DataType::Utf8)));
    for f in &features {
        for n in f.map(|f| f.notes.as_slice()).unwrap_or(&[]) {
            notes.values().append_value(n);
        }
        notes.append(true);
    }
    let item = || Arc::new(list_item(DataType::Float64));
    let mut image_min = ListBuilder::new(Float64Builder::new()).with_field(item());
    let mut image_max = ListBuilder::new(Float64Builder::new()).with_field(item());
    for i in &images {
        let to64 = |v: [f32; 3]| [v[0] as f64, v[1] as f64, v[2] as f64];
        f64_list(&mut image_min, i.map(|i| to64(i.scaling.min)).as_ref());
        f64_list(&mut image_max, i.map(|i| to64(i.scaling.max)).as_ref());
    }
    let duration: Float64Array = rows
        .iter()
        .map(|r| match (r.frame_count, r.fps) {
            (Some(n), Some(fps)) if fps > 0.0 => Some(n as f64 / fps),
            _ => None,
        })
        .collect();
    named_batch(
        schema,
        vec![
            ("sequence_id", strings(rows.iter().map(|r| Some(r.sequence_id.as_str())))),
            ("source_path", strings(rows.iter().map(|r| Some(r.source_path.as_str())))),
            ("source_key", strings(rows.iter().map(|r| Some(r.source_key.as_str())))),
            ("root", strings(rows.iter().map(|r| Some(r.root.as_str())))),
            ("clip", strings(rows.iter().map(|r| Some(r.clip.as_str())))),
            ("format", strings(rows.iter().map(|r| Some(r.format.as_str())))),
            ("status", strings(rows.iter().map(|r| Some(if r.error.is_some() { "error" } else { "ok" })))),
            (
                "error",
                Arc::new(
                    rows.iter()
                        .map(|r| r.error.as_ref().map(|(stage, _, msg)| format!("{stage}: {msg}")))
                        .collect::<StringArray>(),
                ),
            ),
            ("error_stage", strings(rows.iter().map(|r| r.error.as_ref().map(|e| e.0.as_str())))),
            ("error_kind", strings(rows.iter().map(|r| r.error.as_ref().map(|e| e.1.as_str())))),
            ("warnings", Arc::new(warnings.finish())),
            ("frame_count", Arc::new(rows.iter().map(|r| r.frame_count).collect::<Int64Array>())),
            ("fps", Arc::new(rows.iter().map(|r| r.fps).collect::<Float64Array>())),
            ("duration", Arc::new(duration)),
            ("joint_count", Arc::new(rows.iter().map(|r| r.joint_count).collect::<Int32Array>())),
            ("skeleton_id", strings(rows.iter().map(|r| r.skeleton_id.as_deref()))),
            ("content_hash", strings(rows.iter().map(|r| r.content_hash.as_deref()))),
            ("bytes", Arc::new(rows.iter().map(|r| Some(r.bytes)).collect::<Int64Array>())),
            ("mapping_status", strings(features.iter().map(|f| f.map(|f| f.status.as_str())))),
            ("mapping_method", strings(features.iter().map(|f| f.and_then(|f| f.method.as_deref())))),
            ("mapping_confidence", Arc::new(features.iter().map(|f| f.and_then(|f| f.confidence)).collect::<Float32Array>())),
            ("mapping_notes", Arc::new(notes.finish())),
            ("image_height", Arc::new(images.iter().map(|i| i.map(|i| i.height)).collect::<Int32Array>())),
            ("image_frame", strings(images.iter().map(|i| i.map(|i| i.frame.as_str())))),
            ("image_scaling", strings(images.iter().map(|i| i.map(|i| i.scaling.mode.as_str())))),
            ("image_min", Arc::new(image_min.finish())),
            ("image_max", Arc::new(image_max.finish())),
            ("image_divisor", Arc::new(images.iter().map(|i| i.map(|i| i.scaling.divisor as f64)).collect::<Float64Array>())),
            ("leg_length", Arc::new(images.iter().map(|i| i.map(|i| i.leg_length)).collect::<Float64Array>())),
            ("run_id", strings(rows.iter().map(|r| Some(r.run_id.as_str())))),
        ],
    )
}

fn f64_list(b: &mut ListBuilder<Float64Builder>, v: Option<&[f64; 3]>) {
    match v {
        Some(v) => {
            b.values().append_slice(v);
            b.append(true);
        }
        None => b.append(false),
    }
}

/// Converts one skeleton to `skeletons` rows.
pub fn skeleton_batch(schema: &SchemaRef, skeleton_id: &str, skeleton: &crate::motion::Skeleton) -> Result<RecordBatch, ArrowError> {
    let n = skeleton.len();
    let item = || Arc::new(list_item(DataType::Float64));
    let mut offset = ListBuilder::new(Float64Builder::new()).with_field(item());
    let mut end_site = ListBuilder::new(Float64Builder::new()).with_field(item());
    let mut parent = Int32Builder::with_capacity(n);
    let mut channels = StringBuilder::new();
    for j in &skeleton.joints {
        f64_list(&mut offset, Some(&j.offset));
        f64_list(&mut end_site, j.end_site.as_ref());
        parent.append_option(j.parent.map(|p| p as i32));
        let names: Vec<&str> = j.channels.iter().map(|c| c.name()).collect();
        channels.append_value(names.join(" "));
    }
    named_batch(
        schema,
        vec![
            ("skeleton_id", strings(std::iter::repeat_n(Some(skeleton_id), n))),
            ("joint_index", Arc::new(Int32Array::from_iter_values(0..n as i32))),
            ("joint_name", strings(skeleton.joints.iter().map(|j| Some(j.name.as_str())))),
            ("parent_index", Arc::new(parent.finish())),
            ("offset", Arc::new(offset.finish())),
            ("end_site_offset", Arc::new(end_site.finish())),
            ("channels", Arc::new(channels.finish())),
        ],
    )
}

/// Converts frames `[start, end)` of a take's world positions to `frames` rows.
pub fn frames_batch(
    schema: &SchemaRef,
    sequence_id: &str,
    fps: f64,
    positions: &crate::kinematics::WorldPositions,
    start: usize,
    end: usize,
) -> Result<RecordBatch, ArrowError> {
    let per_frame = positions.joint_count * 3;
    let values = Float32Array::from(positions.xyz[start * per_frame..end * per_frame].to_vec());
    let offsets = arrow_buffer::OffsetBuffer::from_lengths(std::iter::repeat_n(per_frame, end - start));
    let list = ListArray::try_new(Arc::new(list_item(DataType::Float32)), offsets, Arc::new(values), None)?;
    let mut time = Float64Builder::with_capacity(end - start);
    for f in start..end {
        time.append_value(f as f64 / fps);
    }
    let mut ids = StringBuilder::with_capacity(end - start, (end - start) * sequence_id.len());
    for _ in start..end {
        ids.append_value(sequence_id);
    }
    named_batch(
        schema,
        vec![
            ("sequence_id", Arc::new(ids.finish())),
            ("frame", Arc::new(Int32Array::from_iter_values(start as i32..end as i32))),
            ("time", Arc::new(time.finish())),
            ("positions", Arc::new(list)),
        ],
    )
}

/// Converts frames `[start, end)` of a take's motion image and canonical positions to
/// `motion_images` rows.
pub fn motion_images_batch(
    schema: &SchemaRef,
    sequence_id: &str,
    image: &crate::features::MotionImage,
    positions: &crate::features::CanonicalPositions,
    start: usize,
    end: usize,
) -> Result<RecordBatch, ArrowError> {
    let n = end - start;
    let column = image.height * 3;
    let pixels = arrow_array::BinaryArray::try_new(
        arrow_buffer::OffsetBuffer::from_lengths(std::iter::repeat_n(column, n)),
        arrow_buffer::Buffer::from_slice_ref(&image.pixels[start * column..end * column]),
        None,
    )?;
    let per_frame = crate::features::CANONICAL_COUNT * 3;
    let values = Float32Array::from(positions.xyz[start * per_frame..end * per_frame].to_vec());
    let offsets = arrow_buffer::OffsetBuffer::from_lengths(std::iter::repeat_n(per_frame, n));
    let local = ListArray::try_new(Arc::new(list_item(DataType::Float32)), offsets, Arc::new(values), None)?;
    named_batch(
        schema,
        vec![
            ("sequence_id", strings(std::iter::repeat_n(Some(sequence_id), n))),
            ("frame", Arc::new(Int32Array::from_iter_values(start as i32..end as i32))),
            ("pixels", Arc::new(pixels)),
            ("local_positions", Arc::new(local)),
        ],
    )
}

/// Converts one take's canonical mapping to `joint_maps` rows.
pub fn joint_maps_batch(
    schema: &SchemaRef,
    sequence_id: &str,
    mapping: &crate::features::CanonicalMapping,
    skeleton: &crate::motion::Skeleton,
) -> Result<RecordBatch, ArrowError> {
    use crate::features::{CanonicalJoint, Source};
    let joints = CanonicalJoint::ALL;
    let sources: Vec<Source> = joints.iter().map(|j| mapping.source(*j)).collect();
    let name = |s: &Source| skeleton.joints.get(s.joint()).map_or("", |j| j.name.as_str());
    named_batch(
        schema,
        vec![
            ("sequence_id", strings(std::iter::repeat_n(Some(sequence_id), joints.len()))),
            ("canonical_index", Arc::new(Int32Array::from_iter_values(0..joints.len() as i32))),
            ("canonical_joint", strings(joints.iter().map(|j| Some(j.id())))),
            ("joint_index", Arc::new(Int32Array::from_iter_values(sources.iter().map(|s| s.joint() as i32)))),
            ("joint_name", strings(sources.iter().map(|s| Some(name(s))))),
            ("derived", Arc::new(sources.iter().map(|s| Some(matches!(s, Source::Derived { .. }))).collect::<arrow_array::BooleanArray>())),
            ("source", Arc::new(sources.iter().map(|s| Some(s.describe(skeleton))).collect::<StringArray>())),
        ],
    )
}
