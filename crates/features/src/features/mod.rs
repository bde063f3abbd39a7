//! Feature stage: any skeleton's motion in, a fixed-size *motion image* out (thesis §4.3).
//!
//! The DT-FCN segmenter sees a take as an RGB image: one column per frame, one row per canonical
//! joint, x/y/z of the joint's position as red/green/blue, scaled to 0..=255 and resized to a
//! fixed height. This module makes that image for rigs that do not share joint names or counts.
//!
//! The stage has three steps, each in its own submodule:
//!
//! 1. [`canonical`]: map a [`Skeleton`](crate::motion::Skeleton) onto the 19
//!    [`CanonicalJoint`]s. Shipped profiles (TOML under `pipelines/profiles/`) name the joints of
//!    the conventions in the corpus (CMU 3dsMax-friendly, CMU Hahne, Bandai Namco, GAMES-105,
//!    Mixamo, Quaternius robot); any other rig goes through a structural heuristic (mirrored limb
//!    pairs, bone lengths, side words in names, rest-pose geometry). Either way the result is
//!    checked against the hierarchy and, where a pose allows, against left/right geometry. A rig
//!    that cannot be mapped with confidence is an [`Unmapped`] error naming what is missing,
//!    never a silently wrong mapping. [`MappingOverrides`] (TOML) fix individual joints.
//! 2. [`image`]: per frame, the 19 canonical positions in a local frame
//!    ([`canonical_positions`], [`LocalFrame`]), then scaling to 0..=255 ([`Scaling`]) and a
//!    bicubic resize of the 19 rows to `H` rows ([`resize::Resampler`], default 224), giving a
//!    [`MotionImage`].
//! 3. [`render`]: a PNG of an image with coloured label strips and a legend, for people, drawn on
//!    `motionlake_viz`'s [`Canvas`] in its [`PRIMITIVE_COLOURS`] (re-exported here).
//!
//! Input: a decoded take (skeleton + motion). Output: [`CanonicalPositions`] (frames × 19 × 3
//! float32, for the lake's columns) and a [`MotionImage`] (frames × H × 3 bytes, column-major:
//! see its doc for the exact layout) with the [`ImageScaling`] that produced it.
//!
//! # Example
//!
//! ```no_run
//! use motionlake_features::features::{self, FeatureOptions, Scaling};
//! # fn demo(take: &motionlake_decode::motion::Take) -> Result<(), Box<dyn std::error::Error>> {
//! let mapping = features::map_take(&take.skeleton, &take.motion, None)?;
//! let positions = features::canonical_positions(&take.skeleton, &take.motion, &mapping, &FeatureOptions::default())?;
//! let resampler = features::Resampler::new(features::DEFAULT_HEIGHT).ok_or("bad height")?;
//! let (image, scaling) = features::motion_image(&positions, &Scaling::PerTake, &resampler)?;
//! assert_eq!(image.column(0).len(), 224 * 3);
//! features::render_png(&image, &[], &features::PRIMITIVE_COLOURS, "take.png")?;
//! # let _ = scaling; Ok(()) }
//! ```

pub mod canonical;
mod fk;
pub mod image;
mod names;
mod profiles;
pub mod render;
pub mod resize;
mod structure;
pub mod timebase;

pub use canonical::{
    builtin_profiles, frame_pose, map_skeleton, map_take, map_with, rest_pose, CanonicalJoint, CanonicalMapping,
    Derivation, MapOptions, MappingOverrides, ReferencePose, Side, SideCheck, Source, SourceSpec, Unmapped,
    CANONICAL_COUNT, DEFAULT_EXTEND_FACTOR,
};
pub use image::{
    canonical_positions, motion_image, CanonicalPositions, DatasetRanges, FeatureError, FeatureOptions,
    ImageScaling, LocalFrame, MotionImage, Scaling, ScalingMode, DEFAULT_HEIGHT,
};
pub use profiles::Profile;
pub use motionlake_viz::{Canvas, PRIMITIVE_COLOURS, UNLABELLED};
pub use render::{render_png, render_png_with, render_rgb, LabelStrip, RenderOptions};
pub use resize::Resampler;
pub use timebase::{legs_held, mirrored, reversed, TimeBase};
