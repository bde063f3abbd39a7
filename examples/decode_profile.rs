//! Decodes and runs FK over the corpus BVH files repeatedly, for profiling.
fn main() {
    let dir = std::env::args().nth(1).unwrap_or_else(|| "../shared/corpus/bandai1/data".into());
    let files: Vec<Vec<u8>> = walkdir::WalkDir::new(dir)
        .into_iter()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "bvh"))
        .map(|e| std::fs::read(e.path()).unwrap())
        .collect();
    let limits = motionlake::limits::Limits::default();
    let t = std::time::Instant::now();
    let mut frames = 0;
    let mut bytes = 0;
    for _ in 0..5 {
        for b in &files {
            let take = motionlake::decode::bvh::decode(b, &limits).unwrap();
            let p = motionlake::kinematics::world_positions(&take.skeleton, &take.motion);
            frames += p.frame_count();
            bytes += b.len();
        }
    }
    let s = t.elapsed().as_secs_f64();
    println!("{:.0} MB/s, {:.0} frames/s", bytes as f64 / 1e6 / s, frames as f64 / s);
}
