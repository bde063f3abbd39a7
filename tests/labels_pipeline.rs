//! The labels stage end to end on real takes: import (CSV, JSON, Parquet) with its rejections,
//! the `labels` table round trip, noisy copies, and evaluation, through the library and the CLI.

mod common;

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;

use arrow_array::{Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use indicatif::ProgressBar;
use motionlake::index::{self, IndexOptions};
use motionlake::labels::contact::{self, ContactParams};
use motionlake::labels::eval;
use motionlake::labels::import;
use motionlake::labels::noise::{self, Corruption};
use motionlake::labels::table::{self, SourceRef, LABELS_TABLE};
use motionlake::labels::vocab::{LabelMap, IGNORE};
use motionlake::labels::{primitive_per_frame, LabelError, Segment};
use motionlake::lake::read;
use motionlake::lake::schema::TableSchema;
use motionlake::lake::Lake;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/labels").join(name)
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_motionlake"))
}

/// A lake of the CMU and GAMES-105 takes (in `dir`).
fn lake(dir: &Path) -> Option<Lake> {
    let roots = vec![common::corpus("permissive/cmu")?, common::corpus("permissive/games105")?];
    index::run(&roots, dir, &IndexOptions { jobs: 2, ..IndexOptions::default() }, &ProgressBar::hidden()).unwrap();
    Some(Lake::open(dir).unwrap())
}

fn id_of(lake: &Lake, suffix: &str) -> String {
    read::sequences(lake).unwrap().into_iter().find(|s| s.source_path.ends_with(suffix)).unwrap().sequence_id
}

fn mixed10() -> LabelMap {
    LabelMap::builtin("mixed-10").unwrap()
}

#[test]
fn csv_json_and_parquet_imports_become_sources() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    // Parquet: by sequence_id, frames as int64, one row with a confidence.
    let walk_forward = id_of(&lake, "games105/walk_forward.bvh");
    let pq = tmp.path().join("forward.parquet");
    let schema = Arc::new(Schema::new(vec![
        Field::new("sequence_id", DataType::Utf8, false),
        Field::new("primitive", DataType::Utf8, false),
        Field::new("start_frame", DataType::Int64, false),
        Field::new("end_frame", DataType::Int64, false),
    ]));
    let batch = RecordBatch::try_new(
        schema.clone(),
        vec![
            Arc::new(StringArray::from(vec![walk_forward.as_str(), walk_forward.as_str()])),
            Arc::new(StringArray::from(vec!["left_step", "right_step"])),
            Arc::new(Int64Array::from(vec![0, 44])),
            Arc::new(Int64Array::from(vec![44, 90])),
        ],
    )
    .unwrap();
    let mut w = parquet::arrow::ArrowWriter::try_new(std::fs::File::create(&pq).unwrap(), schema, None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();

    let files = vec![fixture("walks.csv"), fixture("walks.json"), pq];
    let summary = import::import_files(&lake, &files, &mixed10(), false).unwrap();
    let sources: Vec<&str> = summary.files.iter().map(|f| f.source.as_str()).collect();
    assert_eq!(sources, ["import:walks.csv", "import:walks.json", "import:forward.parquet"]);
    assert_eq!(summary.files.iter().map(|f| (f.segments, f.takes)).collect::<Vec<_>>(), [(11, 2), (5, 1), (2, 1)]);
    assert_eq!(table::list_sources(&lake, LABELS_TABLE).unwrap().len(), 3);

    let rows = table::read_rows(&lake, LABELS_TABLE).unwrap();
    let csv: Vec<_> = rows.iter().filter(|r| r.source == "import:walks.csv").collect();
    let end = csv.iter().find(|r| r.primitive == "end_right_step").unwrap();
    // source_row is the CSV file line (the header is line 1).
    assert_eq!((end.start_frame, end.end_frame, end.source_row), (188, 250, Some(6)));
    assert_eq!(end.annotator.as_deref(), Some("jd"));
    assert!((end.end_time - 250.0 / 120.0).abs() < 1e-3, "{}", end.end_time);
    assert!(!end.run_id.is_empty());
    // JSON times became frames (round(t × fps)): walkF is at 60 fps.
    let json = table::read_source(&lake, &SourceRef::labels("import:walks.json")).unwrap();
    let walkf = &json[&id_of(&lake, "games105/walkF.bvh")];
    assert_eq!(walkf.iter().map(|s| (s.start, s.end)).collect::<Vec<_>>(), [(0, 4), (4, 40), (40, 76), (76, 112), (112, 148)]);
    let conf: Vec<Option<f32>> = rows.iter().filter(|r| r.source == "import:walks.json").map(|r| r.confidence).collect();
    assert!(conf.contains(&Some(0.5)) && conf.contains(&Some(0.9)));
    // Parquet by id; no annotator column → null.
    let pq_rows: Vec<_> = rows.iter().filter(|r| r.source == "import:forward.parquet").collect();
    assert_eq!(pq_rows.len(), 2);
    assert!(pq_rows.iter().all(|r| r.annotator.is_none() && r.sequence_id == walk_forward));

    // Re-importing one file replaces only its source.
    let again = import::import_files(&lake, &[fixture("walks.csv")], &mixed10(), false).unwrap();
    assert_eq!((again.written[0].removed, again.written[0].written, again.written[0].kept), (11, 11, 7));
}

#[test]
fn bad_annotations_are_rejected_with_file_and_row_and_nothing_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    let err = import::import_files(&lake, &[fixture("bad.csv")], &mixed10(), false).unwrap_err();
    let LabelError::Rejected(msg) = &err else { panic!("{err}") };
    // CSV rows are file lines: the header is line 1, the first segment line 2.
    for (row, what) in [
        (3, "overlaps row 2"),
        (4, "outside take"),
        (5, "unknown primitive 'moonwalk'"),
        (6, "no take in the lake has source_path 'cmu/99_99.bvh'"),
        (7, "empty range [330, 330)"),
        (8, "start_frame 'three' is not a number"),
    ] {
        let line = msg.lines().find(|l| l.contains(&format!("bad.csv row {row}:"))).unwrap_or_else(|| panic!("no row {row} in:\n{msg}"));
        assert!(line.contains(what), "row {row}: {line}");
    }
    assert!(!msg.contains("row 2:"), "row 2 is fine:\n{msg}");
    assert!(msg.contains("348 frames"), "{msg}");
    assert!(table::read_rows(&lake, LABELS_TABLE).unwrap().is_empty(), "a rejected file wrote rows");

    // The CLI: exit status 1, the problems on stderr, and a good file in the same call not written either.
    let out = bin().args(["labels", "import"]).arg(fixture("walks.csv")).arg(fixture("bad.csv")).arg("--lake").arg(lake.root()).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.csv row 5: unknown primitive 'moonwalk'") && stderr.contains("nothing was written"), "{stderr}");
    assert!(table::read_rows(&lake, LABELS_TABLE).unwrap().is_empty());
    // A file of the wrong kind, and an unknown lake.
    let out = bin().args(["labels", "import"]).arg(fixture("moonwalk-map.toml")).arg("--lake").arg(lake.root()).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("must end in .csv, .json or .parquet"));
    let out = bin().args(["labels", "import"]).arg(fixture("walks.csv")).arg("--lake").arg(tmp.path().join("nowhere")).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not an indexed lake"));
}

#[test]
fn user_primitives_need_a_map_that_knows_them() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    assert!(matches!(import::import_files(&lake, &[fixture("shuffles.csv")], &mixed10(), false), Err(LabelError::Rejected(_))));
    let map_path = fixture("moonwalk-map.toml");
    let map = LabelMap::load(map_path.to_str().unwrap()).unwrap();
    let s = import::import_files(&lake, &[fixture("shuffles.csv")], &map, false).unwrap();
    assert_eq!(s.files[0].segments, 3);
    // Evaluate the auto-labels against it in the map's classes: steps are never 'moonwalk'.
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let r = eval::evaluate_sources(&lake, &SourceRef::labels("import:shuffles.csv"), &SourceRef::labels(contact::SOURCE), &map, None).unwrap();
    assert_eq!(r.metrics.classes, ["none", "step", "moonwalk"]);
    let moon = &r.metrics.per_class[2];
    assert_eq!((moon.reference_frames, moon.candidate_frames, moon.recall), (986 - 275, 0, Some(0.0)));
    // The moonwalk frames were auto-labelled as steps (column 1) almost entirely.
    let row = &r.metrics.confusion[2];
    assert!(row[1] as f64 > 0.95 * moon.reference_frames as f64, "{row:?}");
}

#[test]
fn the_labels_table_round_trips_and_matches_its_schema() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    import::import_files(&lake, &[fixture("walks.csv")], &mixed10(), false).unwrap();
    let schema = TableSchema::load(LABELS_TABLE).unwrap();
    for path in lake.table_files(LABELS_TABLE).unwrap() {
        let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).unwrap()).unwrap();
        let fields: Vec<(String, DataType, bool)> = reader.schema().fields().iter().map(|f| (f.name().clone(), f.data_type().clone(), f.is_nullable())).collect();
        let expected: Vec<(String, DataType, bool)> = schema.arrow().fields().iter().map(|f| (f.name().clone(), f.data_type().clone(), f.is_nullable())).collect();
        assert_eq!(fields, expected, "{}", path.display());
    }
    let before = table::read_rows(&lake, LABELS_TABLE).unwrap();
    let run = lake.fresh_run_id();
    let rows: Vec<_> = before.iter().cloned().map(|mut r| {
        r.source = "copy".into();
        r.run_id = run.clone();
        r
    }).collect();
    table::replace_source(&lake, "copy", rows.clone(), &run).unwrap();
    let after = table::read_rows(&lake, LABELS_TABLE).unwrap();
    let copied: Vec<_> = after.into_iter().filter(|r| r.source == "copy").collect();
    let mut expected = rows;
    expected.sort_by(|a, b| (&a.sequence_id, a.start_frame).cmp(&(&b.sequence_id, b.start_frame)));
    assert_eq!(copied, expected, "write → read → equal");
    // A used run id is refused rather than writing into a published snapshot.
    assert!(table::replace_source(&lake, "copy", Vec::new(), &run).is_err());
}

/// Frames whose primitive differs between two segment sets.
fn differing(a: &[Segment], b: &[Segment], frames: usize) -> usize {
    primitive_per_frame(a, frames).iter().zip(primitive_per_frame(b, frames)).filter(|(x, y)| **x != *y).count()
}

#[test]
fn noisy_copies_are_seeded_and_evaluate_as_expected() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    contact::label_lake(&lake, &ContactParams::default(), None).unwrap();
    let auto = SourceRef::labels(contact::SOURCE);
    let map = mixed10();
    let same = eval::evaluate_sources(&lake, &auto, &auto, &map, None).unwrap();
    assert_eq!((same.metrics.all.accuracy, same.metrics.all.edit, same.metrics.all.f1.clone()), (100.0, 100.0, vec![100.0; 3]));

    // 100 % random labels over 10 classes: ~10 % of frames keep their class.
    let s = noise::corrupt_source(&lake, &auto, "noise:random-100", Corruption::Random { percent: 100.0 }, 5, &map, false).unwrap();
    let acc = eval::evaluate_sources(&lake, &auto, &SourceRef::labels("noise:random-100"), &map, None).unwrap().metrics.all.accuracy;
    assert!((8.0..12.5).contains(&acc), "{acc}");
    assert!((0.85..0.95).contains(&(s.changed_frames as f64 / s.labelled_frames as f64)), "{s:?}");
    // 20 %: ~18 % change, accuracy ~82 %.
    noise::corrupt_source(&lake, &auto, "noise:random-20", Corruption::Random { percent: 20.0 }, 5, &map, false).unwrap();
    let acc = eval::evaluate_sources(&lake, &auto, &SourceRef::labels("noise:random-20"), &map, None).unwrap().metrics.all.accuracy;
    assert!((79.0..85.0).contains(&acc), "{acc}");

    // By group: each folder scores as its takes alone do, and per take the frames add up.
    let noisy = SourceRef::labels("noise:random-20");
    let groups = eval::evaluate_groups(&lake, &auto, &noisy, &map, None, r"permissive/([a-z0-9]+)/").unwrap();
    assert_eq!(groups.iter().map(|g| g.group.as_str()).collect::<Vec<_>>(), ["cmu", "games105"]);
    let sequences = read::sequences(&lake).unwrap();
    for g in &groups {
        let ids: HashSet<String> = sequences.iter().filter(|s| s.source_path.contains(&format!("/{}/", g.group))).map(|s| s.sequence_id.clone()).collect();
        let alone = eval::evaluate_sources(&lake, &auto, &noisy, &map, Some(&ids)).unwrap();
        assert_eq!(g.metrics, alone.metrics, "{}", g.group);
        let per_take: u64 = alone.per_take.iter().map(|t| t.frames).sum();
        assert_eq!(per_take, alone.metrics.all.frames);
        assert!(alone.per_take.windows(2).all(|w| w[0].accuracy <= w[1].accuracy), "worst first");
        assert!(alone.per_take.iter().all(|t| t.source.as_deref().is_some_and(|s| s.contains(&g.group))));
    }
    let total: u64 = groups.iter().map(|g| g.metrics.all.frames).sum();
    assert_eq!(total, eval::evaluate_sources(&lake, &auto, &noisy, &map, None).unwrap().metrics.all.frames);
    assert!(eval::evaluate_groups(&lake, &auto, &noisy, &map, None, "(unclosed").is_err());
    assert!(eval::evaluate_groups(&lake, &auto, &noisy, &map, None, "no-such-take").is_err());
    // Read once, scored twice: the same figures. A BVH take's name ends with its path (no clip
    // after it), so an anchored pattern puts every take in one group.
    let comparison = eval::Comparison::read(&lake, &auto, &noisy).unwrap();
    assert_eq!(comparison.report(&map, None).unwrap(), eval::evaluate_sources(&lake, &auto, &noisy, &map, None).unwrap());
    let ends = comparison.groups(&map, None, r"\.bvh$").unwrap();
    assert_eq!(ends.len(), 1, "{ends:?}");
    assert_eq!(ends[0].metrics.all.frames, total);

    // Same seed → same labels; another seed → others.
    let read = |src: &str| table::read_source(&lake, &SourceRef::labels(src)).unwrap();
    noise::corrupt_source(&lake, &auto, "noise:b5", Corruption::BoundaryNoise { n: 5 }, 1, &map, false).unwrap();
    noise::corrupt_source(&lake, &auto, "noise:b5-again", Corruption::BoundaryNoise { n: 5 }, 1, &map, false).unwrap();
    noise::corrupt_source(&lake, &auto, "noise:b5-seed2", Corruption::BoundaryNoise { n: 5 }, 2, &map, false).unwrap();
    assert_eq!(read("noise:b5"), read("noise:b5-again"));
    assert_ne!(read("noise:b5"), read("noise:b5-seed2"));

    // Masking: frames in windows of 11 around every boundary become ignore; everything else is
    // unchanged, so the masked copy scores 100 % on the frames it still labels.
    noise::corrupt_source(&lake, &auto, "noise:mask5", Corruption::MaskBoundaries { n: 5 }, 1, &map, false).unwrap();
    let (orig, masked) = (read(contact::SOURCE), read("noise:mask5"));
    let id = id_of(&lake, "cmu/16_34.bvh");
    let boundaries = noise::boundaries(&orig[&id], 348);
    assert_eq!(boundaries.len(), 5, "{boundaries:?}");
    let ignored: usize = masked[&id].iter().filter(|s| s.primitive == IGNORE).map(|s| s.len()).sum();
    // The first boundary is at frame 4, so its window is cut to 0..=9 (10 frames).
    assert_eq!(ignored, 10 + 4 * 11);
    assert_eq!(differing(&orig[&id], &masked[&id], 348), ignored);
    let r = eval::evaluate_sources(&lake, &SourceRef::labels("noise:mask5"), &auto, &map, None).unwrap();
    assert_eq!(r.metrics.all.accuracy, 100.0);
    let all_frames = eval::evaluate_sources(&lake, &auto, &auto, &map, None).unwrap().metrics.all.frames;
    assert!(r.metrics.all.frames < all_frames);

    // Names of other commands' sources are refused.
    assert!(noise::corrupt_source(&lake, &auto, "auto:mine", Corruption::Random { percent: 1.0 }, 1, &map, true).is_err());
    assert!(noise::corrupt_source(&lake, &auto, contact::SOURCE, Corruption::Random { percent: 1.0 }, 1, &map, true).is_err());
}

#[test]
fn eval_cli_prints_markdown_json_and_a_confusion_png() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    let root = lake.root().to_path_buf();
    let run = |args: &[&str]| {
        let out = bin().args(args).arg("--lake").arg(&root).output().unwrap();
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).unwrap()
    };
    run(&["labels", "auto"]);
    let imported = bin().args(["labels", "import"]).arg(fixture("walks.csv")).arg("--lake").arg(&root).output().unwrap();
    assert!(imported.status.success());
    let list = run(&["labels", "list"]);
    assert!(list.contains("auto:contact-v2") && list.contains("import:walks.csv"), "{list}");

    let png = tmp.path().join("confusion.png");
    let md = run(&["eval", "--reference", "import:walks.csv", "--candidate", "auto:contact-v2", "--label-map", "walk-7", "--confusion", png.to_str().unwrap()]);
    assert!(md.contains("| all classes |") && md.contains("| without none |") && md.contains("| end_right_step |"), "{md}");
    assert!(md.contains("2 takes compared"), "{md}");
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let info = decoder.read_info().unwrap().info().clone();
    assert!(info.width > 300 && info.height > 300, "{}x{}", info.width, info.height);

    let json = run(&["eval", "--reference", "import:walks.csv", "--candidate", "auto:contact-v2", "--label-map", "walk-7", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let m = &v["metrics"];
    // The hand annotation puts boundaries within a few frames of the detected landings (16_27's
    // last 31 frames are unannotated and so not scored).
    let acc = m["all"]["accuracy"].as_f64().unwrap();
    assert!((95.0..100.0).contains(&acc), "{acc}");
    assert_eq!(m["all"]["frames"].as_u64(), Some(348 + 213));
    assert_eq!(m["all"]["f1"][2].as_f64(), Some(100.0), "{}", m["all"]);
    assert_eq!(m["classes"].as_array().unwrap().len(), 7);
    assert_eq!(v["only_in_reference"].as_array().unwrap().len(), 0);
    assert_eq!(v["only_in_candidate"].as_array().unwrap().len(), 10);
    // Walk 3 folds the end step into right_step: still a perfect segment match.
    let json3 = run(&["eval", "--reference", "import:walks.csv", "--candidate", "auto:contact-v2", "--label-map", "walk-3", "--json"]);
    let v3: serde_json::Value = serde_json::from_str(&json3).unwrap();
    assert_eq!(v3["metrics"]["classes"], serde_json::json!(["none", "right_step", "left_step"]));

    // Noise from the CLI, reproducible.
    run(&["labels", "corrupt", "--from", "auto:contact-v2", "--to", "noise:r10", "--random", "10", "--seed", "3"]);
    let a = table::read_source(&lake, &SourceRef::labels("noise:r10")).unwrap();
    run(&["labels", "corrupt", "--from", "auto:contact-v2", "--to", "noise:r10", "--random", "10", "--seed", "3"]);
    assert_eq!(a, table::read_source(&lake, &SourceRef::labels("noise:r10")).unwrap());
    let out = bin().args(["labels", "corrupt", "--from", "auto:contact-v2", "--to", "x", "--seed", "3"]).arg("--lake").arg(&root).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "a corruption kind is required");

    // An unknown source names the ones there are.
    let out = bin().args(["eval", "--reference", "import:nope.csv", "--candidate", "auto:contact-v2"]).arg("--lake").arg(&root).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("no label source matching 'import:nope.csv'") && stderr.contains("import:walks.csv"), "{stderr}");

    // A unique prefix names a source; an ambiguous one is refused with the list.
    let prefix = table::read_source(&lake, &SourceRef::labels("noise:r1")).unwrap();
    assert_eq!(prefix, a);
    let out = bin().args(["eval", "--reference", "*", "--candidate", "auto:contact-v2"]).arg("--lake").arg(&root).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("more than one label source matching '*'"), "{stderr}");

    // explain draws a picture and prints the steps.
    let pic = tmp.path().join("explain.png");
    let text = run(&["labels", "explain", "--sequence", "16_34", "-o", pic.to_str().unwrap()]);
    assert!(text.contains("end_right_step") && pic.exists(), "{text}");
}

/// A hostile annotation file (a 20 MB `sequence_id`) and a label map with a 200 KB line get their
/// values cut short in what is printed back: the message names the length, not the bytes.
#[test]
fn echoed_input_is_cut_short() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(lake) = lake(&tmp.path().join("lake")) else { return };
    let huge = "q".repeat(20 << 20);
    let csv = tmp.path().join("huge.csv");
    std::fs::write(&csv, format!("sequence_id,primitive,start_frame,end_frame\n{huge},left_step,0,5\n")).unwrap();
    let out = bin().args(["labels", "import"]).arg(&csv).arg("--lake").arg(lake.root()).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.len() < 1_000, "{} bytes on stderr", stderr.len());
    assert!(stderr.contains(&format!("no take in the lake has sequence_id '{}… (20971520 characters)'", "q".repeat(80))), "{stderr}");

    let map = tmp.path().join("map.toml");
    std::fs::write(&map, format!("name = \"x\"\nclasses = [\"{}]\n", "c".repeat(200_000))).unwrap();
    let out = bin().args(["labels", "import"]).arg(fixture("walks.csv")).arg("--label-map").arg(&map).arg("--lake").arg(lake.root()).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.len() < 2_000, "{} bytes on stderr", stderr.len());
    assert!(stderr.contains("characters)") && stderr.contains("line 2"), "{stderr}");
}
