//! The player from the library: `cargo run --release -p motionlake-view --example page -- LAKE OUT.html [SEQUENCE_ID...]`.
//!
//! What `motionlake view` does without its SQL: every take named (or the first 64), every strip.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args_os().skip(1);
    let (Some(lake), Some(out)) = (args.next(), args.next()) else {
        return Err("usage: page LAKE OUT.html [SEQUENCE_ID...]".into());
    };
    let lake = motionlake_lake::lake::Lake::open(&PathBuf::from(lake))?.pinned()?;
    let input = motionlake_view::ViewInput { takes: args.map(|a| a.to_string_lossy().into_owned()).collect(), selection: Vec::new() };
    let summary = motionlake_view::write_view(&lake, &input, &motionlake_view::ViewConfig::default(), &PathBuf::from(out))?;
    println!("{summary:?}");
    Ok(())
}
