//! `motionlake experiment` over several architectures on the sample takes: the comparison's
//! tables, JSON and plot, with the same folds and noise for every network.

mod common;

use std::path::{Path, PathBuf};

use common::{bin, sample_data};

/// Runs the command line, which must succeed, and returns its standard output.
fn run(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// The sample takes indexed and auto-labelled in `dir/lake`.
fn labelled_sample_lake(dir: &Path) -> PathBuf {
    let lake = dir.join("lake");
    run(&["index", sample_data().to_str().unwrap(), "--lake", lake.to_str().unwrap(), "--quiet"]);
    run(&["labels", "auto", "--lake", lake.to_str().unwrap()]);
    lake
}

#[test]
fn an_experiment_compares_architectures_on_the_same_folds() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = labelled_sample_lake(tmp.path());
    let out = tmp.path().join("results");
    let lake_s = lake.to_str().unwrap();
    let stdout = run(&[
        "experiment", "--lake", lake_s, "--arch", "dtfcn-w1,ffn-balanced,bilstm", "--random", "50", "--folds", "2", "--epochs", "2", "--output",
        out.to_str().unwrap(), "--quiet",
    ]);

    let md = std::fs::read_to_string(out.join("comparison.md")).unwrap();
    assert_eq!(stdout.trim(), md.trim(), "stdout and comparison.md are the same report");
    for want in ["### Clean labels (thesis Table 7.2)", "### Random label noise (thesis Table 7.3)", "| random-50 |", "dtfcn-w1", "ffn-balanced", "bilstm"] {
        assert!(md.contains(want), "missing {want:?} in\n{md}");
    }
    // Parameter counts beside the thesis' where it reports the shape.
    assert!(md.contains("225,290 (=)") && md.contains("378,634 (=)"), "{md}");
    assert!(md.contains("motionlake experiment --lake"), "the report names its command: {md}");

    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("comparison.json")).unwrap()).unwrap();
    let results = json["results"].as_array().unwrap();
    assert_eq!(results.len(), 3);
    let mut held_out_sizes = Vec::new();
    for r in results {
        let conditions = r["conditions"].as_array().unwrap();
        assert_eq!(conditions.iter().map(|c| c["name"].as_str().unwrap()).collect::<Vec<_>>(), ["clean", "random-50"]);
        for c in conditions {
            assert_eq!(c["fold_accuracy"].as_array().unwrap().len(), 2);
            let acc = c["pooled"]["all"]["accuracy"].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&acc));
            held_out_sizes.push(c["pooled"]["all"]["frames"].as_u64().unwrap());
        }
        // The noisy copy is the same for every network: as many labels right.
        assert_eq!(conditions[1]["label_accuracy"], results[0]["conditions"][1]["label_accuracy"]);
        assert!(r["train_seconds"].as_f64().unwrap() > 0.0);
        assert_eq!(r["epochs_trained"].as_u64(), Some(2 * 2 * 2));
    }
    // Same folds for every network and condition: the pooled held-out frames are all takes' frames.
    assert!(held_out_sizes.windows(2).all(|w| w[0] == w[1]), "{held_out_sizes:?}");
    assert_eq!(results[1]["spec"]["balance"], true);
    assert_eq!(results[2]["spec"]["architecture"]["kind"], "bilstm");

    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(out.join("accuracy-vs-noise.png")).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb);
    assert!(info.width > 500 && info.height > 300);
    let colours = [[214, 39, 40], [31, 119, 180], [44, 160, 44]];
    let coloured = buf[..info.buffer_size()].chunks_exact(3).filter(|p| colours.iter().any(|c| c[..] == p[..])).count();
    assert!(coloured > 100, "the three networks' lines are drawn ({coloured} pixels)");
}

#[test]
fn the_cross_dataset_protocol_scores_a_source_it_never_trained_on_in_its_own_frames() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = labelled_sample_lake(tmp.path());
    let out = tmp.path().join("cross");
    let lake_s = lake.to_str().unwrap();
    let stdout = run(&[
        "experiment", "--lake", lake_s, "--split", "cmu/>games105/", "--recipe", "native,30fps+mirror", "--label-maps", "walk-3,mixed-10", "--arch", "dtfcn",
        "--epochs", "2", "--output", out.to_str().unwrap(), "--quiet",
    ]);
    let md = std::fs::read_to_string(out.join("cross-dataset.md")).unwrap();
    assert_eq!(stdout.trim(), md.trim(), "stdout and cross-dataset.md are the same report");
    for want in ["## walk-3", "## mixed-10", "| cmu/ > games105/ | native | dtfcn |", "| cmu/ > games105/ | 30fps+mirror | dtfcn |", "Viterbi F1@50", "learned F1@50"] {
        assert!(md.contains(want), "missing {want:?} in\n{md}");
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("cross-dataset.json")).unwrap()).unwrap();
    let results = json["results"].as_array().unwrap();
    assert_eq!(results.len(), 4, "2 label maps x 2 recipes x 1 split x 1 network");
    let field = |r: &serde_json::Value, k: &str| r[k].as_u64().unwrap();
    for r in results {
        assert!(field(r, "train_takes") >= 3 && field(r, "test_takes") >= 3, "{r}");
        for m in ["test", "decoded", "learned"] {
            let acc = r[m]["all"]["accuracy"].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&acc), "{m}: {acc}");
        }
        assert!((0.0..=100.0).contains(&r["ece"].as_f64().unwrap()));
        // Every recipe scores the same test frames: the GAMES-105 takes' own.
        assert_eq!(r["test"]["all"]["frames"], results[0]["test"]["all"]["frames"]);
        assert_eq!(r["decoded"]["all"]["frames"], results[0]["test"]["all"]["frames"]);
        // Learned minimums: one per class, within their bounds; without a time base, the default.
        let mins: Vec<f64> = r["learned_min_seconds"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        let classes = if r["label_map"] == "walk-3" { 3 } else { 10 };
        assert_eq!(mins.len(), classes, "{r}");
        assert!(mins.iter().all(|m| (0.1..=1.0).contains(m)), "{mins:?}");
        if r["recipe"] == "native" {
            assert!(mins.iter().all(|m| *m == 0.1), "{mins:?}");
        }
    }
    // CMU's steps last about half a second: on the time base some class learns more than 0.1 s.
    assert!(results.iter().filter(|r| r["recipe"] != "native").any(|r| r["learned_min_seconds"].as_array().unwrap().iter().any(|v| v.as_f64().unwrap() > 0.15)), "no minimum was learned");
    // CMU is at 120 fps: on the 30 fps time base it trains on a quarter of the frames.
    let (native, at30) = (field(&results[0], "train_frames") as f64, field(&results[1], "train_frames") as f64);
    assert_eq!((results[0]["recipe"].as_str(), results[1]["recipe"].as_str()), (Some("native"), Some("30fps+mirror")));
    assert!((native / at30 - 4.0).abs() < 0.05, "{native} native frames, {at30} at 30 fps");
}
