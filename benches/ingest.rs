//! Ingest benchmark: prints MB/s and frames/s for the shared corpus.
//!
//! Rows:
//! - `bvh_anim parse` — the bvh_anim crate parsing the BVH files (the bar to beat), in memory;
//! - `decode + FK` — motionlake's BVH decoder plus forward kinematics, in memory;
//! - `index` — `motionlake index` end to end: crawl, read, decode, FK, Parquet (zstd), publish;
//!   once without the feature stage and once with it (canonical mapping + motion images).
//!
//! Each figure is the best of several repetitions at 1 and 2 threads. Run with `make bench` or
//! `cargo bench --bench ingest`; set `MOTIONLAKE_BENCH_ROOTS` (colon-separated) to measure other data.

use std::path::PathBuf;
use std::time::Instant;

use indicatif::ProgressBar;
use motionlake::decode::{bvh, DecodeOptions};
use motionlake::index::{self, FeatureConfig, IndexOptions};
use motionlake::kinematics;
use motionlake::limits::Limits;
use rayon::prelude::*;

const REPEATS: usize = 5;

fn roots() -> Vec<PathBuf> {
    if let Ok(list) = std::env::var("MOTIONLAKE_BENCH_ROOTS") {
        return list.split(':').map(PathBuf::from).collect();
    }
    let corpus = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus");
    ["permissive", "bandai1"].iter().map(|d| corpus.join(d)).filter(|p| p.exists()).collect()
}

fn best<F: FnMut() -> u64>(mut f: F) -> (f64, u64) {
    let mut best = f64::INFINITY;
    let mut out = 0;
    for _ in 0..REPEATS {
        let t = Instant::now();
        out = f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    (best, out)
}

fn main() {
    let roots = roots();
    if roots.is_empty() {
        eprintln!("no corpus found (../shared/corpus); set MOTIONLAKE_BENCH_ROOTS");
        return;
    }
    let crawl = motionlake::crawl::crawl(&roots).expect("crawl");
    let bvh_files: Vec<Vec<u8>> = crawl
        .files
        .iter()
        .filter(|f| f.kind == motionlake::crawl::SourceKind::Motion(motionlake::decode::Format::Bvh))
        .map(|f| std::fs::read(&f.path).expect("read"))
        .collect();
    let bvh_bytes: u64 = bvh_files.iter().map(|b| b.len() as u64).sum();
    let all_bytes = crawl.total_bytes();
    println!(
        "corpus: {} files ({} BVH, {:.1} MB BVH, {:.1} MB in all) under {}",
        crawl.files.len(),
        bvh_files.len(),
        bvh_bytes as f64 / 1e6,
        all_bytes as f64 / 1e6,
        roots.iter().map(|r| r.display().to_string()).collect::<Vec<_>>().join(", ")
    );
    println!("{} cores available, best of {REPEATS} runs\n", std::thread::available_parallelism().map_or(1, |n| n.get()));
    println!("| stage | threads | MB/s | frames/s | vs bvh_anim |");
    println!("|---|---:|---:|---:|---:|");
    let limits = Limits::default();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let (t_oracle, frames_oracle) = pool.install(|| {
            best(|| bvh_files.par_iter().map(|b| bvh_anim::from_bytes(b).map_or(0, |bvh| bvh.frames().len() as u64)).sum())
        });
        let (t_ours, frames_ours) = pool.install(|| {
            best(|| {
                bvh_files
                    .par_iter()
                    .map(|b| match bvh::decode(b, &limits) {
                        Ok(take) => {
                            let p = kinematics::world_positions(&take.skeleton, &take.motion);
                            std::hint::black_box(&p.xyz);
                            p.frame_count() as u64
                        }
                        Err(_) => 0,
                    })
                    .sum()
            })
        });
        let mb = bvh_bytes as f64 / 1e6;
        println!("| bvh_anim parse | {threads} | {:.0} | {:.0} | 1.00 |", mb / t_oracle, frames_oracle as f64 / t_oracle);
        println!("| decode + FK (BVH) | {threads} | {:.0} | {:.0} | {:.2} |", mb / t_ours, frames_ours as f64 / t_ours, t_oracle / t_ours);
        for (label, features) in [("index, no images (--no-images)", None), ("index with motion images", Some(FeatureConfig::default()))] {
            let tmp = tempfile::tempdir().expect("tempdir");
            let options = IndexOptions { jobs: threads, decode: DecodeOptions::default(), features, ..IndexOptions::default() };
            let (t_index, frames_index) = best(|| {
                let s = index::run(&roots, &tmp.path().join("lake"), &options, &ProgressBar::hidden()).expect("index");
                s.frames
            });
            println!(
                "| {label}: end to end, all files, to Parquet | {threads} | {:.0} | {:.0} | |",
                all_bytes as f64 / 1e6 / t_index,
                frames_index as f64 / t_index
            );
        }
    }
}
