//! The test oracle: [`bvh_anim`], an independent BVH parser that `tests/bvh_oracle.rs` compares
//! motionlake's decoder with on every corpus file. It is never used by motionlake itself (it
//! aborts the process on an absurd `Frames:` value); it is a workspace member of its own only so
//! that `cargo build` and `cargo test` compile the dependencies they share the same way.
#![deny(missing_docs)]

pub use bvh_anim;
