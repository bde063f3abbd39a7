//! Ingest benchmark: prints MB/s and frames/s for the shared corpus.
//!
//! Rows:
//! - `bvh_anim parse` — the bvh_anim crate parsing the BVH files (the bar to beat), in memory;
//! - `decode + FK` — motionlake's BVH decoder plus forward kinematics, in memory;
//! - `index` — `motionlake index` end to end: crawl, read, decode, FK, Parquet, publish;
//!   once without the feature stage and once with it (canonical mapping + motion images).
//!
//! Rows run in rounds at 1 and 2 threads; a round runs every row once, so the machine's drift
//! hits all rows of a round alike. MB/s is a row's best round; the ratio to bvh_anim is the median
//! over rounds of the ratio within a round. Every `index` run writes a fresh lake (a rerun into
//! the same lake is incremental and would read nothing), and every row states the frames it
//! processed: a row whose count differs from the corpus's (decoded once up front) stops the bench
//! with an error instead of printing a figure. Run with `make bench` or `cargo bench --bench
//! ingest`; set `MOTIONLAKE_BENCH_ROOTS` (colon-separated) to measure other data.
//!
//! For profiling one row: `MOTIONLAKE_BENCH_ROWS=images` keeps the rows whose name contains that
//! text (bvh_anim, the reference of every ratio, always runs), and `MOTIONLAKE_BENCH_THREADS=1`
//! runs only that thread count.

use std::path::PathBuf;
use std::time::Instant;

use indicatif::ProgressBar;
use motionlake::archive::{self, ArchiveItem, ArchiveLimits};
use motionlake::crawl::SourceKind;
use motionlake::decode::{self, bvh, DecodeOptions};
use motionlake::index::{self, FeatureConfig, IndexOptions};
use motionlake::kinematics;
use motionlake_oracle::bvh_anim;
use motionlake::limits::Limits;
use rayon::prelude::*;

const REPEATS: usize = 9;

fn roots() -> Vec<PathBuf> {
    if let Ok(list) = std::env::var("MOTIONLAKE_BENCH_ROOTS") {
        return list.split(':').map(PathBuf::from).collect();
    }
    let corpus = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/corpus");
    ["permissive", "bandai1"].iter().map(|d| corpus.join(d)).filter(|p| p.exists()).collect()
}

/// One row of the table: a name, the bytes its MB/s counts, the frames each run must process, and
/// a timed run whose input an untimed `prepare` makes.
struct Row<'a> {
    name: String,
    bytes: u64,
    expected: u64,
    prepare: Box<dyn Fn() -> Option<tempfile::TempDir> + 'a>,
    run: Box<dyn Fn(Option<&tempfile::TempDir>) -> u64 + 'a>,
}

/// Every row's time in each of [`REPEATS`] rounds: `times[row][round]`. A round runs every row
/// once, so a slow spell of the machine (this one's speed drifts by up to 2× within minutes)
/// slows the rows of that round alike, and a ratio within one round is fair. Every run must
/// process its row's `expected` frames, or the bench stops: a fast row that did less work is a
/// bug in the bench, not a result.
fn rounds(rows: &[Row]) -> Vec<Vec<f64>> {
    let mut times = vec![Vec::with_capacity(REPEATS); rows.len()];
    for round in 1..=REPEATS {
        for (row, times) in rows.iter().zip(&mut times) {
            let input = (row.prepare)();
            let t = Instant::now();
            let frames = (row.run)(input.as_ref());
            times.push(t.elapsed().as_secs_f64());
            assert_eq!(frames, row.expected, "bench row `{}`, round {round}: processed {frames} frames, the corpus has {}", row.name, row.expected);
        }
    }
    times
}

/// The median of some values (the upper one of the middle two).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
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
    println!("{} cores available; {REPEATS} rounds, each running every row once (each `index` run into a fresh lake); MB/s and frames/s are a row's best round, `vs bvh_anim` the median over rounds of the ratio within a round\n", std::thread::available_parallelism().map_or(1, |n| n.get()));
    println!("| stage | threads | frames | MB/s | frames/s | vs bvh_anim |");
    println!("|---|---:|---:|---:|---:|---:|");
    let only_rows = std::env::var("MOTIONLAKE_BENCH_ROWS").ok();
    let thread_counts: Vec<usize> = match std::env::var("MOTIONLAKE_BENCH_THREADS") {
        Ok(list) => list.split(',').map(|n| n.trim().parse().expect("MOTIONLAKE_BENCH_THREADS: a comma-separated list of thread counts")).collect(),
        Err(_) => vec![1, 2],
    };
    for threads in thread_counts {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().expect("pool");
        let bvh_anim_frames = |b: &Vec<u8>| bvh_anim::from_bytes(b).map_or(0, |bvh| bvh.frames().len() as u64);
        let oracle_frames: u64 = bvh_files.iter().map(bvh_anim_frames).sum();
        let ours = |b: &Vec<u8>| match bvh::decode(b, &limits) {
            Ok(take) => {
                let p = kinematics::world_positions(&take.skeleton, &take.motion);
                std::hint::black_box(&p.xyz);
                p.frame_count() as u64
            }
            Err(_) => 0,
        };
        let pool = &pool;
        let mut rows = vec![
            Row { name: "bvh_anim parse".into(), bytes: bvh_bytes, expected: oracle_frames, prepare: Box::new(|| None), run: Box::new(|_| pool.install(|| bvh_files.par_iter().map(bvh_anim_frames).sum())) },
            Row { name: "decode + FK (BVH)".into(), bytes: bvh_bytes, expected: bvh_frames, prepare: Box::new(|| None), run: Box::new(|_| pool.install(|| bvh_files.par_iter().map(ours).sum())) },
        ];
        for (label, features) in [("index, no images (--no-images)", None), ("index with motion images", Some(FeatureConfig::default()))] {
            let options = IndexOptions { jobs: threads, decode: DecodeOptions::default(), features, ..IndexOptions::default() };
            let roots = &roots;
            rows.push(Row {
                name: format!("{label}: end to end, all files, to Parquet"),
                // The index rows read every file; their ratio is MB/s over all files against
                // bvh_anim's MB/s over the BVH files, as the issue measures it.
                bytes: all_bytes,
                expected: index_frames,
                // A fresh lake per run: the previous run's lake is dropped (removed) outside the clock.
                prepare: Box::new(|| Some(tempfile::tempdir().expect("tempdir"))),
                run: Box::new(move |tmp| {
                    let lake = tmp.expect("a fresh lake").path().join("lake");
                    index::run(roots, &lake, &options, &ProgressBar::hidden()).expect("index").frames
                }),
            });
        }
        // Row 0, bvh_anim, stays whatever the filter says: it is every ratio's reference.
        if let Some(only) = &only_rows {
            let mut first = true;
            rows.retain(|row| std::mem::take(&mut first) || row.name.contains(only.as_str()));
        }
        let times = rounds(&rows);
        // Row 0 is bvh_anim, the reference of every ratio.
        for (row, t) in rows.iter().zip(&times) {
            let bytes = row.bytes as f64;
            let best = t.iter().copied().fold(f64::INFINITY, f64::min);
            let ratio = median(t.iter().zip(&times[0]).map(|(t, oracle)| (bytes / t) / (bvh_bytes as f64 / oracle)).collect());
            println!("| {} | {threads} | {} | {:.0} | {:.0} | {ratio:.2} |", row.name, row.expected, bytes / 1e6 / best, row.expected as f64 / best);
        }
    }
}
