//! Ingest benchmark: prints MB/s and frames/s for the shared corpus.
//!
//! Rows:
//! - `bvh_anim parse` — the bvh_anim crate parsing the BVH files (the bar to beat), in memory;
//! - `decode + FK` — motionlake's BVH decoder plus forward kinematics, in memory;
//! - `index` — `motionlake index` end to end: crawl, read, decode, FK, Parquet (zstd), publish;
//!   once without the feature stage and once with it (canonical mapping + motion images).
//!
//! Each figure is the best of several repetitions at 1 and 2 threads. Every `index` repetition
//! writes a fresh lake (a rerun into the same lake is incremental and would read nothing), and
//! every row states the frames it processed: a row whose count differs from the corpus's (decoded
//! once up front) stops the bench with an error instead of printing a figure. Run with `make bench`
//! or `cargo bench --bench ingest`; set `MOTIONLAKE_BENCH_ROOTS` (colon-separated) to measure
//! other data.

use std::path::PathBuf;
use std::time::Instant;

use indicatif::ProgressBar;
use motionlake::archive::{self, ArchiveItem, ArchiveLimits};
use motionlake::crawl::SourceKind;
use motionlake::decode::{self, bvh, DecodeOptions};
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

/// The best time of [`REPEATS`] runs of `run`, each after its own untimed `prepare`; every run
/// must process `expected` frames, or the bench stops: a fast row that did less work is a bug in
/// the bench, not a result.
fn best<P, R, F>(row: &str, expected: u64, mut prepare: P, mut run: F) -> f64
where
    P: FnMut() -> R,
    F: FnMut(&R) -> u64,
{
    let mut best = f64::INFINITY;
    for repeat in 1..=REPEATS {
        let input = prepare();
        let t = Instant::now();
        let frames = run(&input);
        best = best.min(t.elapsed().as_secs_f64());
        assert_eq!(frames, expected, "bench row `{row}`, run {repeat}: processed {frames} frames, the corpus has {expected}");
    }
    best
}

/// Frames in every take of the crawled files (archive members included), decoded once, the
/// count each `index` row must write.
fn corpus_frames(crawl: &motionlake::crawl::Crawl, options: &DecodeOptions) -> u64 {
    let frames = |takes: Result<Vec<motionlake::motion::Take>, _>| -> u64 {
        takes.map_or(0, |takes| takes.iter().map(|t| t.motion.frame_count() as u64).sum())
    };
    crawl
        .files
        .iter()
        .map(|f| match f.kind {
            SourceKind::Motion(format) => frames(std::fs::read(&f.path).map_err(|_| ()).and_then(|b| decode::decode(format, &b, &f.path, options).map_err(|_| ()))),
            SourceKind::Archive(kind) => {
                let mut sum = 0;
                let _ = archive::for_each_member(&f.path, kind, &ArchiveLimits::default(), &mut |item| {
                    if let ArchiveItem::Member { format, bytes, .. } = item {
                        sum += frames(decode::decode_member(format, &bytes, options).map_err(|_| ()));
                    }
                    true
                });
                sum
            }
        })
        .sum()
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
        .filter(|f| f.kind == SourceKind::Motion(decode::Format::Bvh))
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
    let limits = Limits::default();
    let bvh_frames: u64 = bvh_files.iter().map(|b| bvh::decode(b, &limits).map_or(0, |t| t.motion.frame_count() as u64)).sum();
    let index_frames = corpus_frames(&crawl, &DecodeOptions::default());
    println!("{bvh_frames} BVH frames, {index_frames} frames in all (each row below processes exactly these)");
    println!("{} cores available, best of {REPEATS} runs, each `index` run into a fresh lake\n", std::thread::available_parallelism().map_or(1, |n| n.get()));
    println!("| stage | threads | frames | MB/s | frames/s | vs bvh_anim |");
    println!("|---|---:|---:|---:|---:|---:|");
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let bvh_anim_frames = |b: &Vec<u8>| bvh_anim::from_bytes(b).map_or(0, |bvh| bvh.frames().len() as u64);
        let oracle_frames: u64 = bvh_files.iter().map(bvh_anim_frames).sum();
        let t_oracle = pool.install(|| best("bvh_anim parse", oracle_frames, || (), |_| bvh_files.par_iter().map(bvh_anim_frames).sum()));
        let t_ours = pool.install(|| {
            best("decode + FK", bvh_frames, || (), |_| {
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
        println!("| bvh_anim parse | {threads} | {oracle_frames} | {:.0} | {:.0} | 1.00 |", mb / t_oracle, oracle_frames as f64 / t_oracle);
        println!("| decode + FK (BVH) | {threads} | {bvh_frames} | {:.0} | {:.0} | {:.2} |", mb / t_ours, bvh_frames as f64 / t_ours, t_oracle / t_ours);
        for (label, features) in [("index, no images (--no-images)", None), ("index with motion images", Some(FeatureConfig::default()))] {
            let options = IndexOptions { jobs: threads, decode: DecodeOptions::default(), features, ..IndexOptions::default() };
            let t_index = best(
                label,
                index_frames,
                // A fresh lake per run: the previous run's lake is dropped (removed) outside the clock.
                || tempfile::tempdir().expect("tempdir"),
                |tmp| index::run(&roots, &tmp.path().join("lake"), &options, &ProgressBar::hidden()).expect("index").frames,
            );
            println!(
                "| {label}: end to end, all files, to Parquet | {threads} | {index_frames} | {:.0} | {:.0} | {:.2} |",
                all_bytes as f64 / 1e6 / t_index,
                index_frames as f64 / t_index,
                // MB/s over all files against bvh_anim's MB/s over the BVH files, as the issue measures it.
                (all_bytes as f64 / t_index) / (bvh_bytes as f64 / t_oracle)
            );
        }
    }
}
