//! Inference through ONNX Runtime (`ort`, loaded dynamically): a motionlake `.onnx` file in,
//! per-frame class probabilities out.
//!
//! # The library
//! `ort` is built with `load-dynamic`: nothing links ONNX Runtime, and the shared library is found
//! at run time by [`resolve_library`] (`--ort-lib`, then `ORT_DYLIB_PATH`, then the venv that
//! `make setup` fills). It is loaded once per process ([`runtime`]); a library older than the API
//! `ort` was built for (1.31) is refused with its version in the message.
//!
//! # Exact chunking
//! NormReLU divides by the maximum over the whole take, so a take cannot simply be cut into
//! pieces. Takes up to [`InferenceOptions::max_whole_frames`] run whole. Longer ones run in chunks
//! of `chunk_frames` core frames, each with a halo of `(receptive_field − 1) / 2` frames on both
//! sides (clipped at the take's ends). A core frame's last-hidden-layer value only depends on
//! inputs inside its window, and where the window ends at the take's end the zero padding is the
//! take's own, so core values are the whole-take values. Pass 1 takes the maximum of the graph's
//! `frame_max` output over core frames: the take's NormReLU maximum. Pass 2 reruns each chunk with
//! that maximum fed to the `norm_max` input and keeps its core frames. Memory is bounded by the
//! chunk size, at twice the hidden layers' work.
//!
//! # Example
//! ```no_run
//! use motionlake_model::model::runtime::SegmentModel;
//! # fn image() -> motionlake_features::features::MotionImage { unimplemented!() }
//! let model = SegmentModel::load("model.onnx".as_ref(), None, 0).unwrap();
//! let p = model.predict(&image()).unwrap(); // [frames][classes]
//! println!("{} classes: {:?}", model.card().labels.len(), &p[..model.card().labels.len()]);
//! ```
#![deny(missing_docs)]

use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock, PoisonError};

use ort::session::builder::GraphOptimizationLevel;
use ort::session::Session;
use ort::value::{TensorRef, ValueType};

use super::onnx::{CARD_KEY, FRAME_MAX, INPUT, NORM_MAX, PROBABILITIES};
use super::{ArchKind, ModelCard, ModelError};
use crate::features::MotionImage;

/// The ONNX Runtime release `make setup` installs (PyPI wheel `onnxruntime`).
pub const ORT_RELEASE: &str = "1.31.1";

/// The oldest ONNX Runtime minor version `ort` accepts (its API level).
pub const ORT_MIN_MINOR: u32 = ort::MINOR_VERSION;

/// How to get the library, for error messages.
fn install_hint() -> String {
    format!(
        "run `make setup` (it installs onnxruntime=={ORT_RELEASE} into .setup/venv), or \
         `pip install onnxruntime=={ORT_RELEASE}` and pass \
         `--ort-lib <site-packages>/onnxruntime/capi/libonnxruntime.so.{ORT_RELEASE}` (or set ORT_DYLIB_PATH)"
    )
}

/// The ONNX Runtime library file: `explicit` (the `--ort-lib` flag), else `ORT_DYLIB_PATH`, else
/// the setup venv's `venv/lib/python3*/site-packages/onnxruntime/capi/libonnxruntime.so*` under
/// `$MOTIONLAKE_SETUP_DIR`, or under a `.setup` folder beside one of the executable's ancestors
/// (`target/release/motionlake` → the project's `.setup`).
pub fn resolve_library(explicit: Option<&Path>) -> Result<PathBuf, ModelError> {
    let existing = |p: &Path, from: &str| {
        if p.is_file() {
            Ok(p.to_path_buf())
        } else {
            Err(ModelError::new(format!("ONNX Runtime library {} (from {from}) does not exist; {}", p.display(), install_hint())))
        }
    };
    if let Some(p) = explicit {
        return existing(p, "--ort-lib");
    }
    if let Some(v) = std::env::var_os("ORT_DYLIB_PATH").filter(|v| !v.is_empty()) {
        return existing(Path::new(&v), "ORT_DYLIB_PATH");
    }
    let dirs = setup_dirs();
    if let Some(p) = dirs.iter().find_map(|d| find_in_setup(d)) {
        return Ok(p);
    }
    let looked: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    Err(ModelError::new(format!(
        "ONNX Runtime (libonnxruntime, {ORT_RELEASE} or another 1.{ORT_MIN_MINOR}+) was not found: no --ort-lib, \
         ORT_DYLIB_PATH is unset, and no setup venv has it (looked in {}); {}",
        if looked.is_empty() { "none".to_string() } else { looked.join(", ") },
        install_hint()
    )))
}

/// Setup folders to search: `$MOTIONLAKE_SETUP_DIR`, then `.setup` beside each ancestor of the
/// executable (a test binary sits one level deeper than the CLI).
fn setup_dirs() -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Some(d) = std::env::var_os("MOTIONLAKE_SETUP_DIR").filter(|v| !v.is_empty()) {
        out.push(PathBuf::from(d));
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1).take(5) {
            let d = dir.join(".setup");
            if d.is_dir() && !out.contains(&d) {
                out.push(d);
            }
        }
    }
    out
}

/// `libonnxruntime.so.<ORT_RELEASE>` in a setup venv, else any `libonnxruntime.so*` there (the
/// version check then says what it is).
fn find_in_setup(setup: &Path) -> Option<PathBuf> {
    let lib = setup.join("venv").join("lib");
    let mut pythons: Vec<PathBuf> = std::fs::read_dir(&lib)
        .ok()?
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
        .map(|e| e.path().join("site-packages").join("onnxruntime").join("capi"))
        .collect();
    pythons.sort();
    let stem = format!("{}onnxruntime{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let exact = format!("{stem}.{ORT_RELEASE}");
    let mut fallback = None;
    for capi in pythons.iter().rev() {
        let exact_path = capi.join(&exact);
        if exact_path.is_file() {
            return Some(exact_path);
        }
        if fallback.is_none() {
            fallback = std::fs::read_dir(capi)
                .ok()
                .and_then(|rd| rd.filter_map(Result::ok).map(|e| e.path()).find(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(&stem))));
        }
    }
    fallback
}

/// The loaded ONNX Runtime: its file and its environment (one per process).
pub struct Runtime {
    library: PathBuf,
    build_info: String,
    environment: ort::environment::Environment,
}

impl std::fmt::Debug for Runtime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Runtime").field("library", &self.library).field("build_info", &self.build_info).finish()
    }
}

impl Runtime {
    /// The library file that was loaded.
    pub fn library(&self) -> &Path {
        &self.library
    }

    /// ONNX Runtime's build description (`ORT Build Info: git-branch=rel-1.31.1, ...`).
    pub fn build_info(&self) -> &str {
        &self.build_info
    }
}

static RUNTIME: OnceLock<Runtime> = OnceLock::new();
/// Serializes loading: `ort` keeps the first library that loads, for the life of the process.
static LOADING: Mutex<()> = Mutex::new(());

fn canonical(p: &Path) -> PathBuf {
    std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Loads ONNX Runtime once per process ([`resolve_library`] finds it) and returns it. Later calls
/// return the same runtime; naming a different library file after one is loaded is an error. A
/// failed load leaves nothing behind, so a later call may succeed with another file.
pub fn runtime(explicit: Option<&Path>) -> Result<&'static Runtime, ModelError> {
    let _loading = LOADING.lock().unwrap_or_else(PoisonError::into_inner);
    if let Some(rt) = RUNTIME.get() {
        return match explicit {
            Some(p) if canonical(p) != canonical(&rt.library) => Err(ModelError::new(format!(
                "ONNX Runtime is already loaded from {} in this process; cannot also load {}",
                rt.library.display(),
                p.display()
            ))),
            _ => Ok(rt),
        };
    }
    let path = resolve_library(explicit)?;
    let path = std::path::absolute(&path).unwrap_or(path);
    let builder = ort::init_from(&path).map_err(|e| load_error(e, &path))?;
    // Only after a successful init may ort's API be touched (it would otherwise load a library
    // of its own choosing, and panic where there is none).
    let environment = builder
        .with_name("motionlake")
        .with_telemetry(false)
        .build()
        .map_err(|e| ModelError::new(format!("ONNX Runtime from {} loaded but cannot start: {e}", path.display())))?;
    let build_info = ort::info().to_string();
    Ok(RUNTIME.get_or_init(|| Runtime { library: path, build_info, environment }))
}

fn load_error(e: ort::LoadDynamicError, path: &Path) -> ModelError {
    use ort::LoadDynamicError as E;
    let hint = install_hint();
    ModelError::new(match e {
        E::BadVersion { version_str, path } => format!(
            "{} is ONNX Runtime {version_str}, but motionlake (ort {}) needs ONNX Runtime 1.{ORT_MIN_MINOR} or newer ({ORT_RELEASE} is tested); {hint}",
            path.display(),
            "2.0.0-rc.15"
        ),
        E::Dlopen { error, path } => format!("cannot load ONNX Runtime from {}: {error}; {hint}", path.display()),
        E::MissingApi { path } => format!("{} is not an ONNX Runtime library (it exports no OrtGetApiBase); {hint}", path.display()),
        other => format!("cannot load ONNX Runtime from {}: {other}; {hint}", path.display()),
    })
}

/// How [`SegmentModel::predict`] splits long takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InferenceOptions {
    /// Takes of at most this many frames run in one piece (about 8 KB of memory per frame).
    pub max_whole_frames: usize,
    /// Core frames per chunk for longer takes (each chunk adds a halo on both sides).
    pub chunk_frames: usize,
}

impl Default for InferenceOptions {
    fn default() -> InferenceOptions {
        InferenceOptions { max_whole_frames: 65_536, chunk_frames: 32_768 }
    }
}

/// A loaded segmentation model: its card and ONNX Runtime sessions.
///
/// `predict` may be called from several threads at once: each call takes an idle session from a
/// small pool, or builds one more (sessions are not reentrant in `ort`). Each pooled session keeps
/// its input buffer, so a run converts the image into memory that is already mapped.
pub struct SegmentModel {
    card: ModelCard,
    origin: String,
    bytes: Vec<u8>,
    threads: usize,
    options: InferenceOptions,
    halo: usize,
    runtime: &'static Runtime,
    idle: Mutex<Vec<Worker>>,
}

/// A session and the input buffer it reads.
struct Worker {
    session: Session,
    input: Vec<f32>,
}

impl std::fmt::Debug for SegmentModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SegmentModel").field("origin", &self.origin).field("model_id", &self.card.model_id).field("options", &self.options).finish()
    }
}

/// What one graph run returns.
struct RunOutput {
    /// `[frames][classes]`.
    probabilities: Vec<f32>,
    /// `[frames]`.
    frame_max: Vec<f32>,
}

fn ort_error(what: &str) -> impl Fn(ort::Error) -> ModelError + '_ {
    move |e| ModelError::new(format!("{what}: {e}"))
}

fn tensor_shape(t: &ValueType) -> Option<&[i64]> {
    match t {
        ValueType::Tensor { ty: ort::value::TensorElementType::Float32, shape, .. } => Some(shape),
        _ => None,
    }
}

impl SegmentModel {
    /// Loads a motionlake `.onnx` file: ONNX Runtime from `lib` (see [`resolve_library`]),
    /// `threads` intra-op threads per session (0 = ONNX Runtime's default, one per physical core).
    ///
    /// Checks that the file is an ONNX model with the motionlake interface (`motion_image`
    /// `[1, 3, H, frames]`, `probabilities` `[1, frames, C]`, and for DT-FCN `norm_max` and
    /// `frame_max`) and a valid card in metadata `motionlake.card` that agrees with it.
    pub fn load(path: &Path, lib: Option<&Path>, threads: usize) -> Result<SegmentModel, ModelError> {
        let runtime = runtime(lib)?;
        let origin = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| ModelError::new(format!("cannot read model {origin}: {e}")))?;
        if bytes.is_empty() {
            return Err(ModelError::new(format!("model {origin} is empty, not an ONNX file")));
        }
        let session = new_session(runtime, &bytes, threads).map_err(|e| ModelError::new(format!("{origin} is not an ONNX model ONNX Runtime can load: {e}")))?;
        let card = check_interface(&session, &origin)?;
        let halo = card.receptive_field.saturating_sub(1) / 2;
        Ok(SegmentModel {
            card,
            origin,
            bytes,
            threads,
            options: InferenceOptions::default(),
            halo,
            runtime,
            idle: Mutex::new(vec![Worker { session, input: Vec::new() }]),
        })
    }

    /// The model's card.
    pub fn card(&self) -> &ModelCard {
        &self.card
    }

    /// The ONNX Runtime in use.
    pub fn runtime(&self) -> &'static Runtime {
        self.runtime
    }

    /// Frames of context each side of a frame: `(receptive_field − 1) / 2`.
    pub fn halo(&self) -> usize {
        self.halo
    }

    /// Chunking options.
    pub fn options(&self) -> InferenceOptions {
        self.options
    }

    /// Sets the chunking options (`chunk_frames` 0 counts as 1).
    pub fn set_options(&mut self, options: InferenceOptions) {
        self.options = options;
    }

    /// Class probabilities `[frames][classes]` of a motion image: whole when it has at most
    /// `max_whole_frames` frames, else exactly chunked (module doc). Only DT-FCN models are
    /// chunked; the other families always run the whole take (their memory grows with it).
    pub fn predict(&self, image: &MotionImage) -> Result<Vec<f32>, ModelError> {
        self.check_image(image)?;
        if image.frames <= self.options.max_whole_frames || !self.take_normalized() {
            self.predict_whole(image)
        } else {
            self.predict_chunked(image, self.options.chunk_frames)
        }
    }

    /// [`predict`](Self::predict) in one graph run, whatever the take's length.
    pub fn predict_whole(&self, image: &MotionImage) -> Result<Vec<f32>, ModelError> {
        self.check_image(image)?;
        Ok(self.run(image, 0, image.frames, None)?.probabilities)
    }

    /// [`predict`](Self::predict) in chunks of `chunk_frames` core frames, whatever the take's
    /// length (two passes; equal to the whole-take result up to float rounding). A model other
    /// than DT-FCN runs the whole take.
    pub fn predict_chunked(&self, image: &MotionImage, chunk_frames: usize) -> Result<Vec<f32>, ModelError> {
        self.check_image(image)?;
        let t = image.frames;
        let core = chunk_frames.max(1);
        if core >= t || !self.take_normalized() {
            return self.predict_whole(image);
        }
        // (core start, core end, window start, window end)
        let chunks: Vec<(usize, usize, usize, usize)> = (0..t)
            .step_by(core)
            .map(|c0| {
                let c1 = (c0 + core).min(t);
                (c0, c1, c0.saturating_sub(self.halo), (c1 + self.halo).min(t))
            })
            .collect();
        // Pass 1: the take's NormReLU maximum. ReLU outputs are ≥ 0, so 0 is the neutral start
        // (as in Network::forward).
        let mut max = 0f32;
        for &(c0, c1, w0, w1) in &chunks {
            let out = self.run(image, w0, w1, None)?;
            for &v in &out.frame_max[c0 - w0..c1 - w0] {
                if v > max {
                    max = v;
                }
            }
        }
        // Pass 2: every chunk normalized by it; keep the cores.
        let classes = self.card.labels.len();
        let mut probabilities = Vec::with_capacity(t * classes);
        for &(c0, c1, w0, w1) in &chunks {
            let out = self.run(image, w0, w1, Some(max))?;
            probabilities.extend_from_slice(&out.probabilities[(c0 - w0) * classes..(c1 - w0) * classes]);
        }
        Ok(probabilities)
    }

    /// Whether the graph normalizes by the whole take (DT-FCN: `norm_max` in, `frame_max` out).
    fn take_normalized(&self) -> bool {
        self.card.architecture.kind == ArchKind::Dtfcn
    }

    fn check_image(&self, image: &MotionImage) -> Result<(), ModelError> {
        let h = self.card.architecture.height;
        if image.height != h {
            return Err(ModelError::new(format!("{}: the motion image has {} rows; this model reads {h}", self.origin, image.height)));
        }
        if image.frames == 0 || image.pixels.len() != image.frames * image.height * 3 {
            return Err(ModelError::new(format!(
                "{}: a motion image of {} frames × {} rows needs {} bytes, not {} (and at least one frame)",
                self.origin,
                image.frames,
                image.height,
                image.frames * image.height * 3,
                image.pixels.len()
            )));
        }
        Ok(())
    }

    /// One graph run on frames `w0..w1` of an image, optionally with a given NormReLU maximum.
    fn run(&self, image: &MotionImage, w0: usize, w1: usize, norm_max: Option<f32>) -> Result<RunOutput, ModelError> {
        let taken = self.idle.lock().unwrap_or_else(PoisonError::into_inner).pop();
        let mut worker = match taken {
            Some(w) => w,
            None => Worker { session: new_session(self.runtime, &self.bytes, self.threads).map_err(ort_error(&self.origin))?, input: Vec::new() },
        };
        input_window_into(image, w0, w1, &mut worker.input);
        let result = self.run_on(&mut worker.session, &worker.input, w1 - w0, norm_max);
        self.idle.lock().unwrap_or_else(PoisonError::into_inner).push(worker);
        result
    }

    fn run_on(&self, session: &mut Session, input: &[f32], frames: usize, norm_max: Option<f32>) -> Result<RunOutput, ModelError> {
        let err = ort_error(&self.origin);
        let h = self.card.architecture.height;
        let classes = self.card.labels.len();
        // A view on our buffer: ONNX Runtime reads it in place, no copy.
        let x = TensorRef::from_array_view(([1usize, 3, h, frames], input)).map_err(&err)?;
        let given = [norm_max.unwrap_or(-1.0)];
        let outputs = if self.take_normalized() {
            let m = TensorRef::from_array_view(([1usize], &given[..])).map_err(&err)?;
            session.run(ort::inputs![INPUT => x, NORM_MAX => m]).map_err(&err)?
        } else {
            session.run(ort::inputs![INPUT => x]).map_err(&err)?
        };
        let Some(p) = outputs.get(PROBABILITIES) else {
            return Err(ModelError::new(format!("{}: the run returned no {PROBABILITIES}", self.origin)));
        };
        let (_, p) = p.try_extract_tensor::<f32>().map_err(&err)?;
        let frame_max = match outputs.get(FRAME_MAX) {
            Some(fm) if self.take_normalized() => fm.try_extract_tensor::<f32>().map_err(&err)?.1.to_vec(),
            _ if self.take_normalized() => return Err(ModelError::new(format!("{}: the run returned no {FRAME_MAX}", self.origin))),
            _ => vec![0.0; frames],
        };
        if p.len() != frames * classes || frame_max.len() != frames {
            return Err(ModelError::new(format!(
                "{}: the model returned {} probabilities and {} frame maxima for {frames} frames of {classes} classes",
                self.origin,
                p.len(),
                frame_max.len()
            )));
        }
        Ok(RunOutput { probabilities: p.to_vec(), frame_max })
    }
}

fn new_session(runtime: &Runtime, bytes: &[u8], threads: usize) -> ort::Result<Session> {
    let mut builder = Session::builder(&runtime.environment)?.with_optimization_level(GraphOptimizationLevel::All)?.with_intra_threads(threads)?;
    builder.commit_from_memory(bytes)
}

/// The card of a loaded session, after checking the graph's interface against it. Every model
/// has `motion_image` and `probabilities`; a DT-FCN also has `norm_max` and `frame_max`.
fn check_interface(session: &Session, origin: &str) -> Result<ModelCard, ModelError> {
    let bad = |msg: String| ModelError::new(format!("{origin}: {msg}; it is not a motionlake segmentation model"));
    let names = |v: &[ort::value::Outlet]| v.iter().map(|o| o.name().to_string()).collect::<Vec<_>>().join(", ");
    let input = session
        .inputs()
        .iter()
        .find(|o| o.name() == INPUT)
        .ok_or_else(|| bad(format!("it has no input '{INPUT}' (inputs: {})", names(session.inputs()))))?;
    let image_shape = tensor_shape(input.dtype()).filter(|s| s.len() == 4).ok_or_else(|| {
        bad(format!("input '{INPUT}' is {}, not a float tensor of rank 4 [1, 3, H, frames]", input.dtype()))
    })?;
    let output = |name: &str, rank: usize| {
        let o = session.outputs().iter().find(|o| o.name() == name).ok_or_else(|| bad(format!("it has no output '{name}' (outputs: {})", names(session.outputs()))))?;
        tensor_shape(o.dtype()).filter(|s| s.len() == rank).map(<[i64]>::to_vec).ok_or_else(|| bad(format!("output '{name}' is {}, not a float tensor of rank {rank}", o.dtype())))
    };
    let probabilities = output(PROBABILITIES, 3)?;

    let metadata = session.metadata().map_err(|e| ModelError::new(format!("{origin}: cannot read its metadata: {e}")))?;
    let text = metadata.custom(CARD_KEY).ok_or_else(|| {
        ModelError::new(format!("{origin} has no model card (metadata key '{CARD_KEY}'); export models with motionlake"))
    })?;
    let card: ModelCard = serde_json::from_str(&text).map_err(|e| ModelError::new(format!("{origin}: the model card in '{CARD_KEY}' is not valid: {e}")))?;
    card.validate().map_err(|e| ModelError::new(format!("{origin}: {e}")))?;
    let arch = &card.architecture;
    if arch.kind == ArchKind::Dtfcn {
        // An input backed by an initializer is listed by ONNX Runtime as an overridable
        // initializer, not as an input.
        if !session.overridable_initializers().iter().any(|o| o.name() == NORM_MAX) && !session.inputs().iter().any(|o| o.name() == NORM_MAX) {
            return Err(bad(format!("it has no input '{NORM_MAX}' (inputs: {})", names(session.inputs()))));
        }
        output(FRAME_MAX, 2)?;
    }
    if image_shape[1] != 3 || image_shape[2] != arch.height as i64 {
        return Err(ModelError::new(format!(
            "{origin}: input '{INPUT}' has shape {image_shape:?}, but the card says [1, 3, {}, frames]",
            arch.height
        )));
    }
    if probabilities[2] != card.labels.len() as i64 {
        return Err(ModelError::new(format!(
            "{origin}: the card names {} labels but the output '{PROBABILITIES}' has {} classes",
            card.labels.len(),
            probabilities[2]
        )));
    }
    Ok(card)
}

/// Frames `w0..w1` of a motion image as the graph's input `[1, 3, H, frames]` (planes R, G, B;
/// rows; frames), bytes converted to floats: the one copy of the image inference makes.
pub fn input_window(image: &MotionImage, w0: usize, w1: usize) -> Vec<f32> {
    let mut out = Vec::new();
    input_window_into(image, w0, w1, &mut out);
    out
}

/// [`input_window`] into a reused buffer (fresh pages cost more than the conversion itself).
pub fn input_window_into(image: &MotionImage, w0: usize, w1: usize, out: &mut Vec<f32>) {
    out.clear();
    let h = image.height;
    let column = h * 3;
    if column == 0 {
        return;
    }
    let w1 = w1.min(image.frames).min(image.pixels.len() / column);
    let n = w1.saturating_sub(w0);
    out.resize(column * n, 0.0);
    // Transposed in blocks of 16 frames: the block's columns (16 × 3H bytes) stay in L1 while each
    // destination row gets 16 consecutive floats, one cache line. Frame-outer order would store
    // 3H floats a row apart per frame, and rows a power of two of bytes apart alias in the cache.
    const BLOCK: usize = 16;
    for b0 in (w0..w1).step_by(BLOCK) {
        let b1 = (b0 + BLOCK).min(w1);
        let block = &image.pixels[b0 * column..b1 * column];
        for k in 0..column {
            let (row, channel) = (k / 3, k % 3);
            let dst = &mut out[(channel * h + row) * n + (b0 - w0)..][..b1 - b0];
            for (d, pixels) in dst.iter_mut().zip(block.chunks_exact(column)) {
                *d = f32::from(pixels[k]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_window_matches_image_input() {
        let (height, frames) = (5, 37);
        let pixels: Vec<u8> = (0..frames * height * 3).map(|k| (k * 7 % 256) as u8).collect();
        let image = MotionImage { height, frames, pixels };
        let whole: Vec<f32> = crate::model::dtfcn::image_input(&image);
        assert_eq!(input_window(&image, 0, frames), whole);
        let (w0, w1) = (3, 29);
        let part = input_window(&image, w0, w1);
        for r in 0..3 * height {
            assert_eq!(&part[r * (w1 - w0)..(r + 1) * (w1 - w0)], &whole[r * frames + w0..r * frames + w1]);
        }
    }

    #[test]
    fn a_model_can_be_shared_between_threads() {
        fn shared<T: Send + Sync>() {}
        shared::<SegmentModel>();
    }

    #[test]
    fn a_missing_library_says_how_to_get_one() {
        let e = resolve_library(Some(Path::new("/nonexistent/libonnxruntime.so"))).unwrap_err();
        assert!(e.message.contains("make setup") && e.message.contains("pip install onnxruntime==1.31.1"), "{e}");
    }
}
