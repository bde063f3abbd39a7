//! `motionlake experiment` over several architectures on the sample takes: the comparison's
//! tables, JSON and plot, with the same folds and noise for every network.

mod common;

use common::{bin, sample_data};

#[test]
fn an_experiment_compares_architectures_on_the_same_folds() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    let out = tmp.path().join("results");
    let run = |args: &[&str]| {
        let o = bin().args(args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let lake_s = lake.to_str().unwrap();
    run(&["index", sample_data().to_str().unwrap(), "--lake", lake_s, "--quiet"]);
    run(&["labels", "auto", "--lake", lake_s]);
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
