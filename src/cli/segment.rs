//! `motionlake segment --lake DIR --model model.onnx`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::lake::Lake;
use motionlake::model::runtime::SegmentModel;
use motionlake::segments::{SegmentConfig, SegmentOptions, SegmentSummary};

/// Segment every take into motion primitives with a trained model (ONNX Runtime)
///
/// Runs the model on the motion image of every mapped take it has not segmented yet and
/// publishes two tables:
///
///   frame_predictions   one row per frame: primitive, confidence, every class's probability
///   segments            one row per segment: primitive, start/end frame and time, mean and
///                       minimum confidence of its primitive
///
/// Segments are decoded from the probabilities by Viterbi (--decode viterbi, the default): the
/// most probable labelling in which every primitive lasts at least its minimum duration (the
/// model's, learned per primitive from its training labels, or --min-duration for all) and
/// steps obey their grammar (left and right alternate, a begin step follows none, an end step
/// precedes it). --decode argmax gives the maximal runs of each frame's most probable class.
///
/// A model trained with a time base (every `train` since 0.1: 30 fps) sees each take resampled
/// to that rate, from its canonical positions; its probabilities are mapped back onto the take's
/// own frames, so both tables are in the take's frames and tile it. Older models run every take
/// at its own rate, as before, and the summary says so.
///
/// Rows carry the model's id (a content hash), so several models live side by side; a rerun
/// with the same model skips what it already did (but redoes takes whose file changed since),
/// and --force redoes everything; redone takes replace their rows, never add to them. Any model
/// `motionlake train` writes works (DT-FCN, Dense-FFN, ED-TCN, DilatedTCN, Bi-LSTM): its input
/// scaling is in the file. Takes run whole (exact: DT-FCN's NormReLU max is over the whole take);
/// with a DT-FCN, takes longer than 65,536 frames run in chunks with a receptive-field halo in two
/// passes, which gives the same numbers with bounded memory.
///
/// ONNX Runtime is loaded from --ort-lib, else ORT_DYLIB_PATH, else the project's setup
/// directory (`make setup` installs the onnxruntime==1.31.1 wheel there).
///
/// Examples:
///
///   motionlake segment --lake lake --model sample_data/models/dtfcn-sample.onnx
///
///   motionlake segment --lake lake --model model.onnx --force --sequence 16_27
///
///   motionlake eval --lake lake --reference auto:contact-v2 --candidate segments:<model id>
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct SegmentArgs {
    /// The lake to read and write.
    #[arg(long, value_name = "DIR")]
    pub lake: PathBuf,

    /// The model and whether to redo takes: the same settings as a pipeline's `[segment]`.
    #[command(flatten)]
    pub config: SegmentConfig,

    #[command(flatten)]
    pub runtime: RuntimeArgs,

    /// Only these takes (sequence_id or a unique part of "source_path clip"); repeatable.
    #[arg(long, value_name = "ID")]
    pub sequence: Vec<String>,

    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Options shared by every command that runs a model.
#[derive(Debug, Clone, Args)]
pub struct RuntimeArgs {
    /// The ONNX Runtime library (libonnxruntime.so.1.31.1).
    #[arg(long, value_name = "PATH")]
    pub ort_lib: Option<PathBuf>,

    /// Takes segmented at once (0 = one per core).
    #[arg(long, short = 'j', value_name = "N", default_value_t = 0)]
    pub jobs: usize,

    /// ONNX Runtime threads per take (0 = ONNX Runtime's default). With several takes at once,
    /// 1 keeps every core busy without oversubscribing them.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub ort_threads: usize,
}

/// Loads a model with the runtime options; `index --model` does it before its crawl, so an
/// unusable model or library fails the run before any work.
pub fn load_model(model_path: &std::path::Path, runtime: &RuntimeArgs) -> anyhow::Result<SegmentModel> {
    SegmentModel::load(model_path, runtime.ort_lib.as_deref(), runtime.ort_threads).with_context(|| format!("loading {}", model_path.display()))
}

/// The segment stage's progress bar (frames), hidden with `quiet`.
pub fn progress(quiet: bool) -> indicatif::ProgressBar {
    super::progress_bar(quiet, 0, "segment [{bar:30}] {human_pos}/{human_len} frames {per_sec} {elapsed_precise} (eta {eta})")
}

/// Segments the lake with a loaded model; shared by `segment` and `index --model`.
pub fn segment(lake: &Lake, model: &SegmentModel, runtime: &RuntimeArgs, options: &SegmentOptions, quiet: bool) -> anyhow::Result<SegmentSummary> {
    let bar = progress(quiet);
    let summary = motionlake::pipeline::segment_on_pool(lake, model, options, runtime.jobs, &bar).map_err(|e| anyhow::anyhow!(e))?;
    bar.finish_and_clear();
    Ok(summary)
}

/// Prints a summary for people.
pub fn print_summary(s: &SegmentSummary) {
    if s.takes == 0 {
        println!("model {}: nothing to segment ({} takes already segmented; --force redoes them)", s.model_id, s.already_segmented);
    } else {
        println!(
            "model {}: segmented {} takes ({} frames) into {} segments in {:.1} s ({:.0} frames/s of inference)",
            s.model_id,
            s.takes,
            s.frames,
            s.segments,
            s.seconds,
            s.frames_per_second()
        );
        let classes: Vec<String> = s.per_class.iter().map(|(c, n)| format!("{c} {n}")).collect();
        println!("  segments per class: {}", classes.join(", "));
        println!("  segments decoded by {}", s.decoder.as_str());
        match s.frame_rate {
            Some(rate) if s.resampled > 0 => println!("  time base {rate} fps: {} takes resampled to it, results mapped back onto their own frames", s.resampled),
            Some(rate) => println!("  time base {rate} fps: every take was at it already"),
            None => println!("  the model has no time base (trained before it existed): every take ran at its own frame rate; retrain for one"),
        }
        if s.already_segmented > 0 {
            println!("  {} takes were already segmented by this model (kept)", s.already_segmented);
        }
        if s.changed > 0 {
            println!("  {} takes changed since this model segmented them: segmented again", s.changed);
        }
        if s.replaced_segments > 0 {
            println!("  replaced {} earlier segments of this model", s.replaced_segments);
        }
    }
    if !s.skipped.is_empty() {
        println!("  {} takes skipped:", s.skipped.len());
        for t in s.skipped.iter().take(10) {
            println!("    {}: {}", t.sequence_id, t.reason);
        }
    }
}

/// Runs `segment`.
pub fn run(args: SegmentArgs) -> anyhow::Result<ExitCode> {
    args.config.validate()?;
    let lake = Lake::open(&args.lake)?;
    let only = super::labels::selected(&lake, &args.sequence)?;
    let options = SegmentOptions { only, ..args.config.options() };
    let model = load_model(&args.config.model, &args.runtime)?;
    let summary = segment(&lake, &model, &args.runtime, &options, args.quiet || args.json)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(&summary);
        if summary.takes > 0 {
            println!("tables: {}/segments, {}/frame_predictions", args.lake.display(), args.lake.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
