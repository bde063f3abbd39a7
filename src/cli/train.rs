//! `motionlake train --lake DIR --labels SOURCE --label-map MAP -o model.onnx`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use motionlake::labels::eval::{evaluate, Metrics, Report, TakeFrames};
use motionlake::labels::plot;
use motionlake::labels::vocab::LabelMap;
use motionlake::lake::{write_atomic, Lake};
use motionlake::model::onnx;
use motionlake::model::config::TrainConfig;
use motionlake::model::{ArchKind, Architecture, Model};
use motionlake::model::calibrate::HeldOutFrames;
use motionlake::model::train::{self, EpochReport, Example, Holdout, TrainOptions};
use serde_json::json;

/// Train a segmentation network on labelled takes and write it as an ONNX model
///
/// By default trains the dilated temporal fully-convolutional network of the thesis (ch. 7.4) on
/// the motion images of every take that SOURCE labels, with the classes of --label-map:
///
///   conv H x w over the image, 64 filters          dilation 1
///   1-D convs of width w, 64/128/256/512 filters   dilations w, w^2, w^3, w^4
///   ReLU after each, NormReLU on the last, dropout 0.5 (training only), 1 x 1 conv, softmax
///
/// w = 3 gives 663,562 parameters and a receptive field of 243 frames (w = 1: 225,290 / 1;
/// w = 5: 1,101,834 / 3,125). --arch picks one of the networks the thesis compares it with
/// (parameters for H = 224, 10 classes; docs/model.md has the details):
///
///   dtfcn       DT-FCN (above)                                    663,562   RF 243
///   ffn         Dense-FFN, one frame: 672 -> 512 -> 512 -> C      612,362   RF 1
///   edtcn       Lea et al.'s encoder-decoder TCN, kernel 25     1,613,770   RF 148
///   dilatedtcn  Lea et al.'s causal dilated TCN, 4 x 6 blocks       388,874   RF 254
///   bilstm      bidirectional LSTM, 64 units per direction        378,634   whole take
///
/// The benchmarks read their input scaled to [-1, 1], DT-FCN the bytes 0..255 (as in the
/// thesis, §7.5.4); the scaling is stored in the model, so `segment` needs no flag.
///
/// Training uses whole takes (no windows), --batch takes per Adam step (1e-3, 0.9, 0.999),
/// cross-entropy over the frames that have a class; unlabelled frames and frames labelled
/// 'ignore' (e.g. masked boundaries from `labels corrupt`) carry no loss. --balance scores, each
/// epoch, only as many random frames of each class as the rarest class has (thesis §5.2.2, the
/// Dense-FFN's class-balanced training).
///
/// One time base: every take is resampled to --frame-rate (30 fps by default) before the network,
/// from its canonical positions (the image is then made as `index` makes it), so the receptive
/// field spans the same seconds whatever rate an archive was captured at. The rate is stored in
/// the model; `segment` resamples each take to it and maps the probabilities back onto the take's
/// own frames. --native-rate trains as models before the time base did.
///
/// Augmentation, drawn per take and epoch from --seed (reproducible): half the takes are
/// mirrored (left and right joints swapped, the lateral axis negated, left and right classes
/// swapped; --no-mirror), and each is played at a speed drawn from --speed (0.8-1.25x;
/// --no-speed). --noise SIGMA adds Gaussian noise to every position (in leg lengths; off by
/// default). --reverse plays half the takes backwards (auto-labelled takes labelled again on
/// the reversed motion) and --still-legs holds the legs of a quarter still (both off by
/// default). docs/cross-dataset has the ablation behind these defaults.
///
/// Takes are held out by take, never by frame: --holdout F keeps a seeded fraction aside and
/// reports its metrics every epoch; --folds K runs K-fold cross-validation first (each take is
/// held out once), then trains the exported model on all takes. --receptive-field-study trains
/// w = 1, 3 and 5 on the same split and prints thesis Table 7.1 with held-out accuracy.
///
/// Confidence is calibrated: a temperature is fitted on the held-out takes (or, with --folds, on
/// every fold's held-out takes) to minimize their negative log-likelihood, stored in the model and
/// applied by `segment`; the summary prints the expected calibration error before and after.
///
/// The ONNX file carries everything inference needs in its metadata (labels, image settings,
/// architecture, frame rate, temperature, a training summary); `motionlake segment --model FILE`
/// reads it.
///
/// Options can come from a TOML file (--config): keys are the long option names with '_' for
/// '-' (lake, labels, label_map, output, width, filters, epochs, batch, learning_rate, dropout,
/// seed, holdout, folds, sequence, arch, input_range, balance, frame_rate, native_rate, no_mirror,
/// reverse, still_legs, speed, no_speed, noise); options on the command line win.
///
/// Examples:
///
///   motionlake labels auto --lake lake
///   motionlake train --lake lake --labels auto:contact-v2 --label-map mixed-10 -o model.onnx
///
///   motionlake train --config pipelines/train-sample.toml
///
///   motionlake train --lake lake --labels noise:r30 --folds 7 --epochs 100 --report cv.json
///
///   motionlake train --lake lake --arch bilstm --folds 3 --epochs 60 -o bilstm.onnx
///   motionlake train --lake lake --arch dtfcn --input-range symmetric --folds 3 --epochs 20
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct TrainArgs {
    /// What to train on, which network, and how (also the keys of --config).
    #[command(flatten)]
    pub settings: TrainConfig,

    /// Read options from this TOML file (command-line options override it).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// Train w = 1, 3 and 5 on the same split and report parameters, receptive field and
    /// accuracy (thesis Table 7.1); writes no model unless -o is given (then the w = 3 one).
    #[arg(long)]
    pub receptive_field_study: bool,

    /// Worker threads (0 = one per core).
    #[arg(long, short = 'j', value_name = "N", default_value_t = 0)]
    pub jobs: usize,

    /// Write the full report (per-epoch figures, metrics) as JSON here.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,

    /// Draw the held-out confusion matrix as a PNG here.
    #[arg(long, value_name = "FILE")]
    pub confusion: Option<PathBuf>,

    /// Print the report as JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,

    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

fn progress(quiet: bool, epochs: usize, what: &str) -> ProgressBar {
    if quiet {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(epochs as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix} epoch {pos}/{len} [{bar:30}] {elapsed_precise} (eta {eta}) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(what.to_string());
    bar
}

fn epoch_message(r: &EpochReport) -> String {
    let held = r.holdout_accuracy.map_or(String::new(), |a| format!("  held-out {a:.1}%"));
    format!("loss {:.3}  train {:.1}%{held}", r.loss, r.train_accuracy)
}

/// One training run's outcome.
struct Trained {
    net: Model,
    epochs: Vec<EpochReport>,
    /// Predictions on the held-out takes, and their metrics.
    holdout_takes: Vec<TakeFrames>,
    holdout: Option<Metrics>,
}

fn run_one(arch: Architecture, tr: &[&Example], held: &[&Example], options: &TrainOptions, classes: &[String], bar: &ProgressBar) -> anyhow::Result<Trained> {
    let (net, epochs) = train::train(arch, tr, held, options, |r| {
        bar.set_message(epoch_message(r));
        bar.inc(1);
    })?;
    let holdout_takes = train::predict_takes(&net, held)?;
    let holdout = (!held.is_empty()).then(|| evaluate(&holdout_takes, classes));
    Ok(Trained { net, epochs, holdout_takes, holdout })
}

fn metrics_json(m: &Metrics) -> serde_json::Value {
    json!({
        "accuracy": m.all.accuracy,
        "edit": m.all.edit,
        "f1": m.all.f1,
        "accuracy_without_none": m.without_none.as_ref().map(|w| w.accuracy),
        "f1_without_none": m.without_none.as_ref().map(|w| w.f1.clone()),
        "frames": m.all.frames,
        "takes": m.takes,
    })
}

fn metrics_line(m: &Metrics) -> String {
    format!(
        "accuracy {:.1}%  edit {:.1}  F1@{{10,25,50}} {:.1} / {:.1} / {:.1}  ({} takes, {} frames)",
        m.all.accuracy,
        m.all.edit,
        m.all.f1.first().copied().unwrap_or(0.0),
        m.all.f1.get(1).copied().unwrap_or(0.0),
        m.all.f1.get(2).copied().unwrap_or(0.0),
        m.takes,
        m.all.frames
    )
}

/// Runs `train`.
pub fn run(args: TrainArgs) -> anyhow::Result<ExitCode> {
    let file = match &args.config {
        Some(p) => TrainConfig::load(p)?,
        None => TrainConfig::default(),
    };
    let config = args.settings.clone().over(file);
    config.validate()?;
    if args.jobs > 0 {
        // The global pool: training's per-take gradients run on it.
        let _ = rayon::ThreadPoolBuilder::new().num_threads(args.jobs).build_global();
    }
    let Some(lake_dir) = config.lake.clone() else {
        bail!("no lake: give --lake DIR (or `lake = \"...\"` in --config)");
    };
    let lake = Lake::open(&lake_dir)?.pinned()?;
    let map = LabelMap::load(config.label_map())?;
    let output = config.output.clone();
    let options = config.options();
    let kind = config.kind();
    if args.receptive_field_study && kind != ArchKind::Dtfcn {
        bail!("--receptive-field-study trains DT-FCN w = 1, 3, 5; it does not combine with --arch {kind}");
    }
    let folds = config.folds;
    let holdout_fraction = config.holdout_fraction();
    if output.is_none() && folds.is_none() && !args.receptive_field_study {
        bail!("no output: give -o model.onnx (or `output = \"...\"` in --config), or --folds / --receptive-field-study to only evaluate");
    }
    let only = super::labels::selected(&lake, &config.sequence)?;
    let source = config.source();
    let frame_rate = config.frame_rate();
    let load = train::LoadOptions { only: only.as_ref(), frame_rate, positions: !options.augment.is_off(), reversed_labels: options.augment.reverse };
    let data = train::load_training_data_with(&lake, &source, &map, &load)?;
    let examples: Vec<&Example> = data.examples.iter().collect();
    let classes = map.classes.clone();
    let arch_for = |w: usize| config.architecture_with_width(data.image.height, classes.len(), Some(w));
    let arch = config.architecture(data.image.height, classes.len());
    arch.validate()?;
    if !args.json {
        eprintln!(
            "training {} on {} takes ({} frames) labelled by '{source}', classes of '{}'",
            arch.describe(),
            examples.len(),
            examples.iter().map(|e| e.frames).sum::<usize>(),
            map.name
        );
        let rate = frame_rate.map_or("each take at its own frame rate (--native-rate)".to_string(), |r| format!("on a {r} fps time base"));
        eprintln!("  {rate}; augmentation: {}", options.augment.describe());
        if !data.without_image.is_empty() {
            eprintln!("  {} labelled takes have no motion image (not mapped) and are left out", data.without_image.len());
        }
        if !data.without_classes.is_empty() {
            eprintln!("  {} labelled takes have no frame of a '{}' class and are left out", data.without_classes.len(), map.name);
        }
    }
    let mut report = json!({
        "label_source": source.to_string(),
        "label_map": map.name,
        "options": options,
        "architecture": arch,
        "parameters": arch.parameter_count(),
        "receptive_field": arch.receptive_field(),
    });
    let mut summary_lines: Vec<String> = Vec::new();

    // Held-out frames the exported model's temperature is fitted on: its own held-out takes, or
    // else every fold's.
    let mut cv_frames = HeldOutFrames::new(classes.len());
    // Cross-validation.
    if let Some(k) = folds {
        let mut fold_reports = Vec::new();
        let mut pooled: Vec<TakeFrames> = Vec::new();
        for train::Fold { index, train: tr, held_out: held, .. } in train::k_folds(&data.examples, k, options.seed)? {
            let bar = progress(args.quiet || args.json, options.epochs, &format!("fold {}/{k}", index + 1));
            let t = run_one(arch.clone(), &tr, &held, &TrainOptions { eval_every: options.epochs, ..options.clone() }, &classes, &bar)?;
            bar.finish_and_clear();
            let m = t.holdout.as_ref().context("a fold holds out no take")?;
            let last = t.epochs.last().copied();
            summary_lines.push(format!("fold {}/{k}: train {:.1}%  held-out {}", index + 1, last.map_or(0.0, |l| l.train_accuracy), metrics_line(m)));
            pooled.extend(t.holdout_takes);
            cv_frames.add_predictions(&t.net, &held)?;
            fold_reports.push(json!({ "fold": index, "train_takes": tr.len(), "held_out_takes": held.len(), "train_accuracy": last.map(|l| l.train_accuracy), "held_out": metrics_json(m) }));
        }
        let all = evaluate(&pooled, &classes);
        summary_lines.push(format!("{k}-fold, pooled over all takes: {}", metrics_line(&all)));
        if let Some(path) = &args.confusion {
            plot::confusion_canvas(&all.confusion, &classes, &format!("{k}-fold {} vs {source} ({})", kind.display_name(), map.name)).write_png(path)?;
        }
        report["cross_validation"] = json!({ "folds": k, "per_fold": fold_reports, "pooled": metrics_json(&all) });
    }

    // Receptive-field study (thesis Table 7.1) on one held-out split.
    let mut study_w3: Option<Trained> = None;
    if args.receptive_field_study {
        let fraction = if holdout_fraction > 0.0 { holdout_fraction } else { 0.2 };
        let (tr, held) = train::split(&data.examples, Holdout::Fraction(fraction), options.seed)?;
        let tr: Vec<&Example> = tr.iter().map(|&i| &data.examples[i]).collect();
        let held: Vec<&Example> = held.iter().map(|&i| &data.examples[i]).collect();
        let mut rows = Vec::new();
        summary_lines.push("| w | parameters | receptive field | train acc. | held-out acc. | edit | F1@50 | s/epoch |".into());
        summary_lines.push("|---:|---:|---:|---:|---:|---:|---:|---:|".into());
        for w in [1, 3, 5] {
            let a = arch_for(w);
            let bar = progress(args.quiet || args.json, options.epochs, &format!("w={w}"));
            let t = run_one(a.clone(), &tr, &held, &TrainOptions { eval_every: options.epochs, ..options.clone() }, &classes, &bar)?;
            bar.finish_and_clear();
            let m = t.holdout.as_ref().context("the split holds out no take")?;
            let last = t.epochs.last().copied().context("no epoch")?;
            summary_lines.push(format!(
                "| {w} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
                a.parameter_count(),
                a.receptive_field(),
                last.train_accuracy,
                m.all.accuracy,
                m.all.edit,
                m.all.f1.get(2).copied().unwrap_or(0.0),
                last.seconds / options.epochs as f64
            ));
            rows.push(json!({ "width": w, "parameters": a.parameter_count(), "receptive_field": a.receptive_field(), "train_accuracy": last.train_accuracy, "held_out": metrics_json(m), "seconds_per_epoch": last.seconds / options.epochs as f64 }));
            if w == 3 && w == arch.width {
                study_w3 = Some(t);
            }
        }
        report["receptive_field_study"] = json!(rows);
    }

    // The exported model.
    if let Some(output) = &output {
        let (trained, tr_n, held_n) = match study_w3 {
            Some(t) if folds.is_none() => {
                let (tr, held) = train::split(&data.examples, Holdout::Fraction(if holdout_fraction > 0.0 { holdout_fraction } else { 0.2 }), options.seed)?;
                (t, tr, held)
            }
            _ => {
                let holdout = if folds.is_some() || holdout_fraction <= 0.0 { Holdout::None } else { Holdout::Fraction(holdout_fraction) };
                let (tr, held) = train::split(&data.examples, holdout, options.seed)?;
                let trs: Vec<&Example> = tr.iter().map(|&i| &data.examples[i]).collect();
                let helds: Vec<&Example> = held.iter().map(|&i| &data.examples[i]).collect();
                let bar = progress(args.quiet || args.json, options.epochs, "model");
                let t = run_one(arch.clone(), &trs, &helds, &options, &classes, &bar)?;
                bar.finish_and_clear();
                (t, tr, held)
            }
        };
        let trs: Vec<&Example> = tr_n.iter().map(|&i| &data.examples[i]).collect();
        let helds: Vec<&Example> = held_n.iter().map(|&i| &data.examples[i]).collect();
        let last = trained.epochs.last().copied().context("no epoch")?;
        let seconds = last.seconds;
        let mut training = json!({
            "label_source": source.to_string(),
            "train": train::describe(&trs),
            "held_out": train::describe(&helds),
            "held_out_takes": helds.iter().map(|e| e.sequence_id.clone()).collect::<Vec<_>>(),
            "epochs": options.epochs,
            "batch": options.batch,
            "learning_rate": options.learning_rate,
            "dropout": options.dropout_for(&arch),
            "balance": options.balance,
            "frame_rate": frame_rate,
            "augmentation": options.augment,
            "seed": options.seed,
            "final_loss": last.loss,
            "train_accuracy": last.train_accuracy,
            "seconds": seconds,
        });
        if let Some(m) = &trained.holdout {
            training["held_out_metrics"] = metrics_json(m);
            summary_lines.push(format!("held-out: {}", metrics_line(m)));
            if folds.is_none() {
                if let Some(path) = &args.confusion {
                    plot::confusion_canvas(&m.confusion, &classes, &format!("{} vs {source} ({}), held out", kind.display_name(), map.name)).write_png(path)?;
                }
            }
        }
        if let Some(cv) = report.get("cross_validation") {
            training["cross_validation"] = cv["pooled"].clone();
        }
        let mut frames = HeldOutFrames::new(classes.len());
        frames.add_predictions(&trained.net, &helds)?;
        let (fitted_on, frames) = if frames.is_empty() { ("the folds' held-out takes", &cv_frames) } else { ("the held-out takes", &frames) };
        let calibration = frames.fit();
        if let Some(c) = &calibration {
            training["calibration"] = json!({ "temperature": c.temperature, "ece_before": c.ece_before, "ece_after": c.ece_after, "frames": c.frames, "fitted_on": fitted_on });
            summary_lines.push(format!(
                "calibration: temperature {:.2} fitted on {} frames of {fitted_on}; expected calibration error {:.1}% -> {:.1}%",
                c.temperature, c.frames, c.ece_before, c.ece_after
            ));
        }
        let mut card = train::model_card(&trained.net, &map, &data.image, training);
        card.temperature = calibration.map(|c| c.temperature);
        card.min_seconds = train::learned_min_seconds(&trs, classes.len(), frame_rate);
        if let Some(m) = &card.min_seconds {
            let each: Vec<String> = classes.iter().zip(m).map(|(c, s)| format!("{c} {s:.2} s")).collect();
            summary_lines.push(format!("decoding: shortest segments learned from the training labels: {}", each.join(", ")));
        }
        let bytes = onnx::export(&trained.net, &card)?;
        let model_id = onnx::model_id(&trained.net, &card)?;
        if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        write_atomic(output, &bytes).with_context(|| format!("writing {}", output.display()))?;
        summary_lines.push(format!(
            "model {model_id}: {} ({} KiB), {} epochs in {:.0} s ({:.2} s/epoch), final loss {:.3}, train accuracy {:.1}%",
            output.display(),
            bytes.len() / 1024,
            options.epochs,
            seconds,
            seconds / options.epochs as f64,
            last.loss,
            last.train_accuracy
        ));
        report["model"] = json!({ "path": output, "model_id": model_id, "epochs": trained.epochs, "held_out": trained.holdout.as_ref().map(metrics_json) });
        if let (Some(m), false) = (&trained.holdout, args.json) {
            let r = Report {
                reference: source.to_string(),
                candidate: format!("model {model_id}"),
                label_map: map.name.clone(),
                only_in_reference: Vec::new(),
                only_in_candidate: Vec::new(),
                unknown_primitives: Default::default(),
                metrics: m.clone(),
                per_take: Vec::new(),
            };
            println!("{}", r.markdown());
        }
    }
    if let Some(path) = &args.report {
        write_atomic(path, serde_json::to_string_pretty(&report)?.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for l in summary_lines {
            println!("{l}");
        }
        if let Some(p) = &args.confusion {
            println!("confusion matrix: {}", p.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
