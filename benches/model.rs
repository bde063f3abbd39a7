//! Model benchmark: DT-FCN inference and training throughput against a measured GEMM roofline.
//!
//! Rows (printed as a markdown table):
//! - `sgemm roofline` — `matrixmultiply::sgemm` on 512 × 512 × 4096 blocks, 1 thread and one
//!   block per thread on all threads: the best a convolution built on GEMM can reach here;
//! - `ort inference` — the exported w = 3 network through ONNX Runtime (whole takes of 4,096
//!   frames), 1 and 2 intra-op threads, and 2 takes at once with 1 thread each;
//! - `own forward` — the training code's forward pass (f32), for comparison;
//! - `segment` against onnxruntime from Python (a second table): `motionlake segment` over 201
//!   short takes (bandai1 + permissive), whole run and inference alone, against
//!   benches/ort_python_peer.py on 2,000-frame inputs with the same model and threads;
//! - `training epoch` — forward + backward + Adam over bandai1-sized data (31,914 frames in 174
//!   takes; real bandai1 motion images when `../shared/corpus/bandai1` exists, random ones
//!   otherwise), extrapolated to 100 epochs.
//!
//! FLOP counts are 2 × multiply-adds of the convolutions (1.33 MFLOP per frame at w = 3, C = 10;
//! backward ≈ 2 × forward without the first layer's input gradient). Run: `cargo bench --bench
//! model` (ONNX Runtime is found as `motionlake segment` finds it; its rows are skipped without).

use std::path::{Path, PathBuf};
use std::time::Instant;

use motionlake::features::MotionImage;
use motionlake::random::SplitMix64;
use motionlake::model::dtfcn::{Architecture, DtFcn};
use motionlake::model::onnx;
use motionlake::model::runtime::SegmentModel;
use motionlake::model::train::{self, Example, TrainOptions};
use rayon::prelude::*;

fn best_of<F: FnMut()>(n: usize, mut f: F) -> f64 {
    (0..n)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn random_image(frames: usize, seed: u64) -> MotionImage {
    let mut rng = SplitMix64::new(seed);
    MotionImage { height: 224, frames, pixels: (0..frames * 224 * 3).map(|_| rng.next_u64() as u8).collect() }
}

fn sgemm_gflops(threads: usize) -> f64 {
    let (m, k, n) = (512, 512, 4096);
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let secs = best_of(5, || {
        pool.install(|| {
            (0..threads).into_par_iter().for_each(|_| {
                let mut c = vec![0f32; m * n];
                // SAFETY: a, b, c are m×k, k×n, m×n row-major and distinct.
                unsafe {
                    matrixmultiply::sgemm(m, k, n, 1.0, a.as_ptr(), k as isize, 1, b.as_ptr(), n as isize, 1, 0.0, c.as_mut_ptr(), n as isize, 1);
                }
                std::hint::black_box(&c);
            })
        })
    });
    (2 * m * k * n * threads) as f64 / secs / 1e9
}

fn bandai_examples() -> (Vec<Example>, &'static str) {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus/bandai1");
    if dir.exists() {
        let tmp = tempfile::tempdir().expect("tmp");
        let lake_dir = tmp.path().join("lake");
        if motionlake::index::run(&[dir], &lake_dir, &Default::default(), &indicatif::ProgressBar::hidden()).is_ok() {
            if let Ok(lake) = motionlake::lake::Lake::open(&lake_dir) {
                let ids = motionlake::lake::read::motion_images(&lake, None).unwrap_or_default();
                let mut ex: Vec<Example> = ids
                    .iter()
                    .map(|(id, img)| {
                        let classes: Vec<Option<usize>> = (0..img.frames).map(|f| Some((f / 16) % 10)).collect();
                        Example::new(id.clone(), img, &classes)
                    })
                    .collect();
                ex.sort_by(|a, b| a.sequence_id.cmp(&b.sequence_id));
                if !ex.is_empty() {
                    return (ex, "bandai1 images");
                }
            }
        }
    }
    // 174 takes of 140..227 frames: 31,914 frames like bandai1.
    let mut ex = Vec::new();
    let mut total = 0;
    for i in 0..174usize {
        let frames = if i < 173 { 140 + (i * 37) % 88 } else { 31_914 - total };
        total += frames;
        let classes: Vec<Option<usize>> = (0..frames).map(|f| Some((f / 16) % 10)).collect();
        ex.push(Example::new(format!("t{i}"), &random_image(frames, i as u64), &classes));
    }
    (ex, "random images")
}

/// The Python with onnxruntime that `make setup` installs: `MOTIONLAKE_PYTHON`, else the setup
/// directory's venv (`MOTIONLAKE_SETUP_DIR`, else the project's `.setup`).
fn peer_python() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("MOTIONLAKE_PYTHON").filter(|v| !v.is_empty()) {
        return Some(PathBuf::from(p));
    }
    let setup = std::env::var_os("MOTIONLAKE_SETUP_DIR").map_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join(".setup"), PathBuf::from);
    Some(setup.join("venv/bin/python")).filter(|p| p.exists())
}

/// onnxruntime from Python on `frames`-frame inputs with `threads` intra-op threads: best frames/s
/// of `rounds` runs (benches/ort_python_peer.py).
fn python_peer(python: &Path, model: &Path, frames: usize, threads: usize, rounds: usize) -> Result<f64, String> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/ort_python_peer.py");
    let out = std::process::Command::new(python)
        .arg(&script)
        .arg(model)
        .args([frames.to_string(), threads.to_string(), rounds.to_string()])
        .output()
        .map_err(|e| format!("{}: {e}", python.display()))?;
    if !out.status.success() {
        return Err(String::from_utf8_lossy(&out.stderr).lines().last().unwrap_or("failed").to_string());
    }
    String::from_utf8_lossy(&out.stdout).trim().parse::<f64>().map_err(|e| format!("peer printed no number: {e}"))
}

/// `motionlake segment` on an archive of short takes (bandai1 + permissive: 201 takes of about
/// 190 frames) against onnxruntime from Python on 2,000-frame inputs, same model and cores.
/// Rounds alternate the two, so the machine's drift hits both alike.
fn segment_against_python(threads: usize) {
    const ROUNDS: usize = 5;
    const PEER_FRAMES: usize = 2000;
    let corpus = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus");
    let roots: Vec<PathBuf> = ["permissive", "bandai1"].iter().map(|d| corpus.join(d)).filter(|p| p.exists()).collect();
    let model_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/models/dtfcn-sample.onnx");
    println!("\n`segment` on short takes against onnxruntime from Python (model {}; {ROUNDS} alternating rounds: frames/s is the best round, `vs peer` the median of the ratio within a round)\n", model_path.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned()));
    let Some(python) = peer_python() else {
        println!("skipped: no Python with onnxruntime (run `make setup`, or set MOTIONLAKE_PYTHON)");
        return;
    };
    let model = match SegmentModel::load(&model_path, None, 1) {
        Ok(m) => m,
        Err(e) => return println!("skipped: {e}"),
    };
    let tmp = tempfile::tempdir().expect("tmp");
    let lake_dir = tmp.path().join("lake");
    motionlake::index::run(&roots, &lake_dir, &Default::default(), &indicatif::ProgressBar::hidden()).expect("index");
    let lake = motionlake::lake::Lake::open(&lake_dir).expect("lake");
    // Every take with a motion image (the unmappable glTF test rigs have none) is segmented.
    let infos = motionlake::lake::read::image_infos(&lake).expect("image infos");
    let expected: usize = motionlake::lake::read::sequences(&lake).expect("sequences").iter().filter(|s| infos.contains_key(&s.sequence_id)).map(|s| s.frame_count).sum();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
    let options = motionlake::segments::SegmentOptions { force: true, ..Default::default() };
    // frames/s per round: (whole run, inference alone, peer)
    let mut per_round: Vec<(f64, f64, f64)> = Vec::new();
    let mut takes = 0;
    for _ in 0..ROUNDS {
        let summary = pool.install(|| motionlake::segments::segment_lake(&lake, &model, &options, &indicatif::ProgressBar::hidden())).expect("segment");
        assert_eq!(summary.frames, expected, "segment must process every frame that has a motion image");
        takes = summary.takes;
        let peer = match python_peer(&python, &model_path, PEER_FRAMES, threads, 5) {
            Ok(fps) => fps,
            Err(e) => return println!("skipped: the Python peer failed: {e}"),
        };
        per_round.push((summary.frames as f64 / summary.seconds, summary.frames_per_second(), peer));
    }
    let best = |f: fn(&(f64, f64, f64)) -> f64| per_round.iter().map(f).fold(0f64, f64::max);
    let median_ratio = |f: fn(&(f64, f64, f64)) -> f64| {
        let mut r: Vec<f64> = per_round.iter().map(|x| f(x) / x.2).collect();
        r.sort_by(f64::total_cmp);
        r[r.len() / 2]
    };
    let (whole, inference, peer) = (best(|x| x.0), best(|x| x.1), best(|x| x.2));
    let (whole_ratio, inference_ratio) = (median_ratio(|x| x.0), median_ratio(|x| x.1));
    let mean = expected as f64 / takes.max(1) as f64;
    println!("| what | threads | frames/s | vs peer |");
    println!("|---|---:|---:|---:|");
    println!("| onnxruntime from Python, {PEER_FRAMES}-frame inputs ({threads} intra-op threads) | {threads} | {peer:.0} | 1.00 |");
    println!("| segment, whole run: read images, infer, write both tables ({takes} takes, {mean:.0} frames each) | {threads} | {whole:.0} | {whole_ratio:.2} |");
    println!("| segment, inference only (same runs) | {threads} | {inference:.0} | {inference_ratio:.2} |");
}

fn main() {
    let arch = Architecture::thesis(3, 10);
    let flop = arch.flops_per_frame() as f64;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("DT-FCN w=3: {} parameters, receptive field {}, {:.3} MFLOP/frame; {threads} hardware threads\n", arch.parameter_count(), arch.receptive_field(), flop / 1e6);
    let roof1 = sgemm_gflops(1);
    let roof_all = sgemm_gflops(threads);
    println!("| what | threads | frames/s | GFLOP/s | % of sgemm roofline |");
    println!("|---|---:|---:|---:|---:|");
    println!("| sgemm roofline (512×512×4096) | 1 | | {roof1:.1} | 100 |");
    println!("| sgemm roofline (512×512×4096) | {threads} | | {roof_all:.1} | 100 |");
    let row = |what: &str, t: usize, fps: f64, roof: f64| {
        let g = fps * flop / 1e9;
        println!("| {what} | {t} | {fps:.0} | {g:.1} | {:.0} |", 100.0 * g / roof);
    };

    let net = DtFcn::new(arch.clone(), 1).expect("net");
    let frames = 4096;
    let image = random_image(frames, 9);

    // ONNX Runtime.
    let tmp = tempfile::tempdir().expect("tmp");
    let map = motionlake::labels::vocab::LabelMap::builtin("mixed-10").expect("map");
    let settings = train::ImageSettings { height: 224, frame: "body".into(), scaling: "per_take".into(), dataset_ranges: None, frame_rate: None };
    let model: motionlake::model::Model = net.clone().into();
    let card = train::model_card(&model, &map, &settings, serde_json::json!({"bench": true}));
    let path = tmp.path().join("bench.onnx");
    std::fs::write(&path, onnx::export(&model, &card).expect("export")).expect("write");
    for t in [1, threads] {
        match SegmentModel::load(&path, None, t) {
            Ok(model) => {
                let _ = model.predict(&image);
                let secs = best_of(5, || {
                    model.predict(&image).expect("predict");
                });
                row("ort inference, 1 take of 4,096 frames", t, frames as f64 / secs, if t == 1 { roof1 } else { roof_all });
            }
            Err(e) => {
                println!("| ort inference | {t} | skipped: {e} | | |");
                break;
            }
        }
    }
    if let Ok(model) = SegmentModel::load(&path, None, 1) {
        let images: Vec<MotionImage> = (0..threads).map(|i| random_image(frames, i as u64)).collect();
        let _ = images.par_iter().map(|im| model.predict(im).map(|_| ())).collect::<Result<Vec<()>, _>>();
        let secs = best_of(5, || {
            images.par_iter().for_each(|im| {
                model.predict(im).expect("predict");
            })
        });
        row(&format!("ort inference, {threads} takes at once × 1 thread"), threads, (threads * frames) as f64 / secs, roof_all);
    }

    // Our own forward (training code).
    let input = motionlake::model::dtfcn::image_input::<f32>(&image);
    let secs = best_of(3, || {
        net.forward(&input, frames).expect("forward");
    });
    row("own forward (f32, matrixmultiply)", 1, frames as f64 / secs, roof1);

    // Training epoch on bandai1-sized data.
    let (examples, what) = bandai_examples();
    let refs: Vec<&Example> = examples.iter().collect();
    let total: usize = examples.iter().map(|e| e.frames).sum();
    let options = TrainOptions { epochs: 1, ..TrainOptions::default() };
    let secs = best_of(2, || {
        train::train(arch.clone(), &refs, &[], &options, |_| {}).expect("train");
    });
    let train_flop = 3.0 * flop - 2.0 * (arch.layers()[0].inputs * arch.layers()[0].outputs * arch.width) as f64;
    let g = total as f64 * train_flop / secs / 1e9;
    println!("| training epoch ({} takes, {total} frames, {what}, batch {}) | {threads} | {:.0} | {g:.1} | {:.0} |", examples.len(), options.batch, total as f64 / secs, 100.0 * g / roof_all);
    println!("\ntraining: {secs:.2} s per epoch → 100 epochs in {:.1} min (target ≤ 10 min)", 100.0 * secs / 60.0);
    segment_against_python(threads);
}
