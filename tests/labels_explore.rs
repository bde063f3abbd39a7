use std::path::PathBuf;
use motionlake::labels::contact::{self, runs, ContactParams};
use motionlake::lake::Lake;

#[test]
#[ignore]
fn explore() {
    let lake_dir = PathBuf::from(std::env::var("LAKE").unwrap_or("/tmp/lk/all".into()));
    let filter = std::env::var("TAKES").unwrap_or_default();
    let lake = Lake::open(&lake_dir).unwrap();
    let (labelled, skipped) = contact::label_takes(&lake, &ContactParams::default(), None).unwrap();
    for s in &skipped { println!("SKIP {} {}", s.source_path, s.reason); }
    for (info, l) in &labelled {
        if !filter.split(',').any(|f| info.source_path.contains(f) ) { continue; }
        let a = &l.analysis;
        println!("== {} {} frames={} fps={} L={:.2} up={:?} floor={:.2}", info.source_path, info.clip, a.frames(), a.fps, a.leg_length, a.up, a.floor);
        for s in 0..2 {
            let r: Vec<String> = runs(&a.contact[s]).iter().map(|r| format!("{}{}-{}", if r.on {"C"} else {"s"}, r.start, r.end)).collect();
            println!("  {} {}", ["L","R"][s], r.join(" "));
        }
        let st: Vec<String> = runs(&a.standing).iter().filter(|r| r.on).map(|r| format!("{}-{}", r.start, r.end)).collect();
        println!("  standing {}", st.join(" "));
        for s in &l.steps {
            println!("  step {} {:?} {}-{} landed={} dh={:.0} travel={:.2} turn={}", ["L","R"][s.side], s.kind, s.start, s.end, s.landed, s.heading_change_deg, s.travel, s.turn);
        }
        let segs: Vec<String> = l.segments.iter().map(|s| format!("{}[{},{})", s.primitive, s.start, s.end)).collect();
        println!("  segs {}", segs.join(" "));
    }
}
