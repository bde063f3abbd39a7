//! The index stage end to end: files on disk in, a lake that matches its schemas out.

mod common;

use std::collections::{HashMap, HashSet};
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use arrow_array::{Array, Int64Array, ListArray, Float32Array};
use indicatif::ProgressBar;
use motionlake::index::{self, IndexOptions, IndexSummary};
use motionlake::lake::schema::{TableSchema, SCHEMA_FILES};
use motionlake::lake::Lake;

use common::{rows, strings};

fn index(roots: &[PathBuf], lake: &Path, jobs: usize) -> IndexSummary {
    let options = IndexOptions { jobs, ..IndexOptions::default() };
    index::run(roots, lake, &options, &ProgressBar::hidden()).expect("index run")
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_motionlake"))
}

#[test]
fn every_schema_file_is_embedded_and_valid() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas");
    let mut on_disk: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    on_disk.sort();
    let mut embedded: Vec<String> = SCHEMA_FILES.iter().map(|(n, _)| n.to_string()).collect();
    embedded.sort();
    assert_eq!(on_disk, embedded, "schemas/ and SCHEMA_FILES disagree");
    for (name, text) in SCHEMA_FILES {
        let s = TableSchema::parse(name, text).unwrap();
        assert_eq!(&s.name, name);
        assert!(!s.columns.is_empty());
        for k in &s.key {
            assert!(s.columns.iter().any(|c| &c.name == k), "{name}: key {k} is not a column");
        }
        for c in &s.columns {
            assert!(c.description.len() > 10, "{name}.{} needs a real description", c.name);
        }
    }
}

#[test]
fn written_files_match_their_schema_files() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let summary = index(&[common::sample_data()], &lake_dir, 2);
    assert!(summary.takes > 0);
    let lake = Lake::open(&lake_dir).unwrap();
    for table in index::TABLES {
        let files = lake.table_files(table).unwrap();
        assert!(!files.is_empty(), "{table} has no files");
        let want = TableSchema::load(table).unwrap().arrow();
        for f in files {
            let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(fs::File::open(&f).unwrap()).unwrap();
            assert_eq!(reader.schema().fields(), want.fields(), "{}", f.display());
            let meta = reader.metadata();
            let schema = TableSchema::load(table).unwrap();
            for chunk in meta.row_group(0).columns() {
                let path = chunk.column_path().string();
                let root = path.split('.').next().unwrap();
                let type_name = &schema.columns.iter().find(|c| c.name == root).unwrap().type_name;
                let codec = chunk.compression();
                // The image bytes are stored raw and floats in LZ4 (issue 17: compressing them was
                // the largest cost of indexing); all else zstd.
                if type_name == "binary" {
                    assert_eq!(codec, parquet::basic::Compression::UNCOMPRESSED, "{table}.{path}");
                } else if type_name.contains("float") {
                    assert_eq!(codec, parquet::basic::Compression::LZ4_RAW, "{table}.{path}");
                } else {
                    assert!(matches!(codec, parquet::basic::Compression::ZSTD(_)), "{table}.{path} is {codec:?}, not zstd");
                }
                // Floats are split into byte streams (the exponent bytes then compress).
                let split = chunk.encodings().any(|e| e == parquet::basic::Encoding::BYTE_STREAM_SPLIT);
                assert_eq!(split, type_name.contains("float"), "{table}.{path} ({type_name}): encodings {:?}", chunk.encodings().collect::<Vec<_>>());
            }
        }
    }
}

#[test]
fn sample_data_lake_has_consistent_tables() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let summary = index(&[common::sample_data()], &lake_dir, 2);
    let lake = Lake::open(&lake_dir).unwrap();
    let seqs = lake.read_table("sequences").unwrap();
    let frames = lake.read_table("frames").unwrap();
    let skels = lake.read_table("skeletons").unwrap();
    assert_eq!(rows(&seqs) as u64, summary.takes + summary.files_failed);
    assert_eq!(rows(&frames) as u64, summary.frames);

    // Every take's frame_count equals its rows in frames; ids are unique; every skeleton exists.
    let ids = strings(&seqs, "sequence_id");
    let unique: HashSet<_> = ids.iter().collect();
    assert_eq!(unique.len(), ids.len(), "duplicate sequence ids");
    let mut frames_per_seq: HashMap<String, i64> = HashMap::new();
    for id in strings(&frames, "sequence_id") {
        *frames_per_seq.entry(id.unwrap()).or_default() += 1;
    }
    let skeleton_ids: HashSet<_> = strings(&skels, "skeleton_id").into_iter().collect();
    let statuses = strings(&seqs, "status");
    let seq_skel = strings(&seqs, "skeleton_id");
    let mut counts = Vec::new();
    for b in &seqs {
        let c = b.column_by_name("frame_count").unwrap().as_any().downcast_ref::<Int64Array>().unwrap();
        counts.extend((0..c.len()).map(|i| c.is_valid(i).then(|| c.value(i))));
    }
    for i in 0..ids.len() {
        if statuses[i].as_deref() == Some("ok") {
            let id = ids[i].clone().unwrap();
            assert_eq!(counts[i], Some(*frames_per_seq.get(&id).unwrap_or(&0)), "frame_count of {id}");
            assert!(skeleton_ids.contains(&seq_skel[i]), "skeleton of {id} missing");
        }
    }

    // positions hold joint_count × 3 finite values per frame.
    for b in &frames {
        let list = b.column_by_name("positions").unwrap().as_any().downcast_ref::<ListArray>().unwrap();
        let values = list.values().as_any().downcast_ref::<Float32Array>().unwrap();
        assert!(values.values().iter().all(|v| v.is_finite()));
        for i in 0..list.len() {
            assert_eq!(list.value_length(i) % 3, 0);
        }
    }

    // No temporary file is ever visible in a table directory.
    for table in index::TABLES {
        for e in fs::read_dir(lake_dir.join(table)).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(name.ends_with(".parquet") && !name.starts_with('.'), "{table}/{name} visible");
        }
    }
}

#[test]
fn rerun_reads_nothing_new_and_force_replaces_instead_of_duplicating() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let root = common::sample_data().join("games105");
    let first = index(&[root.clone()], &lake_dir, 1);
    let second = index(&[root.clone()], &lake_dir, 2);
    assert_ne!(first.run_id, second.run_id);
    assert_eq!((second.files, second.files_unchanged, second.frames), (0, first.files, 0), "an unchanged archive is not read again");
    let lake = Lake::open(&lake_dir).unwrap();
    assert_eq!(rows(&lake.read_table("frames").unwrap()) as u64, first.frames);
    let runs = strings(&lake.read_table("sequences").unwrap(), "run_id");
    assert!(runs.iter().all(|r| r.as_deref() == Some(first.run_id.as_str())), "the first run's rows stay");

    let options = IndexOptions { jobs: 2, force: true, ..IndexOptions::default() };
    let third = index::run(&[root], &lake_dir, &options, &ProgressBar::hidden()).unwrap();
    assert_eq!(third.files, first.files);
    assert_eq!(rows(&lake.read_table("frames").unwrap()) as u64, first.frames, "replaced, not duplicated");
    let runs = strings(&lake.read_table("sequences").unwrap(), "run_id");
    assert!(runs.iter().all(|r| r.as_deref() == Some(third.run_id.as_str())));
    // Old snapshots are gone; only the live one remains.
    let snapshots: Vec<_> = fs::read_dir(lake_dir.join(".lake/snapshots")).unwrap().collect();
    assert_eq!(snapshots.len(), 1);
    assert_eq!(fs::read_to_string(lake_dir.join(".lake/CURRENT")).unwrap(), third.run_id);
}

#[test]
fn bad_files_become_error_rows_and_the_run_goes_on() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("in");
    fs::create_dir_all(root.join("sub")).unwrap();
    fs::copy(common::sample_data().join("games105/walk_forward.bvh"), root.join("good.bvh")).unwrap();
    fs::write(root.join("sub/bad.bvh"), "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xrotation Wrotation Zrotation\n}\n").unwrap();
    fs::write(root.join("empty.BVH"), "").unwrap();
    fs::write(root.join("broken.glb"), b"glTF\x02\x00\x00\x00garbage").unwrap();
    fs::write(root.join("notes.txt"), "not motion").unwrap();
    let lake_dir = tmp.path().join("lake");
    let s = index(&[root.clone()], &lake_dir, 2);
    assert_eq!(s.files, 4, "notes.txt is not a motion file");
    assert_eq!(s.files_ok, 1);
    assert_eq!(s.files_failed, 3);
    assert_eq!(s.errors_by_kind.values().sum::<u64>(), 3);
    assert_eq!(s.errors_by_kind.get("empty"), Some(&1));
    let kind_of = |name: &str| s.failures.iter().find(|f| f.source_path.ends_with(name)).map(|f| f.kind.as_str());
    assert_eq!(kind_of("sub/bad.bvh"), Some("syntax"));
    assert!(kind_of("broken.glb").is_some());
    let lake = Lake::open(&lake_dir).unwrap();
    let seqs = lake.read_table("sequences").unwrap();
    let paths = strings(&seqs, "source_path");
    let errors = strings(&seqs, "error");
    let i = paths.iter().position(|p| p.as_deref().unwrap().ends_with("sub/bad.bvh")).unwrap();
    let e = errors[i].clone().unwrap();
    assert!(e.starts_with("decode: line 5:") && e.contains("Wrotation"), "{e}");
    assert_eq!(strings(&seqs, "error_stage")[i].as_deref(), Some("decode"));
    let good = paths.iter().position(|p| p.as_deref().unwrap().ends_with("good.bvh")).unwrap();
    assert_eq!(strings(&seqs, "status")[good].as_deref(), Some("ok"));
    assert_eq!(errors[good], None);
}

#[test]
fn sequence_ids_are_stable_across_runs_and_lakes() {
    let tmp = tempfile::tempdir().unwrap();
    let root = common::sample_data().join("games105");
    index(&[root.clone()], &tmp.path().join("a"), 1);
    index(&[root], &tmp.path().join("b"), 2);
    let read = |d: &str| {
        let mut v = strings(&Lake::open(&tmp.path().join(d)).unwrap().read_table("sequences").unwrap(), "sequence_id");
        v.sort();
        v
    };
    assert_eq!(read("a"), read("b"));
    assert_eq!(index::sequence_id("x/a.bvh", ""), index::sequence_id("x/a.bvh", ""));
    assert_ne!(index::sequence_id("x/a.bvh", ""), index::sequence_id("x/a.bvh", "Walk"));
}

#[test]
fn whole_corpus_indexes_without_a_single_error() {
    let (Some(permissive), Some(bandai)) = (common::corpus("permissive"), common::corpus("bandai1")) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let s = index(&[permissive, bandai], &tmp.path().join("lake"), 2);
    assert!(s.failures.is_empty(), "failures: {:#?}", s.failures);
    // 174 Bandai takes + 15 permissive BVH files, plus one take per glTF animation (14 + 1 + 1).
    assert_eq!(s.files, 174 + 12 + 3);
    assert_eq!(s.takes, 174 + 12 + 16);
    // Every rig maps onto the canonical joints except RiggedSimple, a two-joint cylinder.
    assert_eq!(s.takes_unmapped, 1);
    assert_eq!(s.takes_mapped, s.takes - 1);

    // A writer ends a row group once it holds 8 MiB, after the take that crossed it, so that the
    // data reaches the disk during the run (issue 17). The corpus's 33 MB of motion images, over
    // two workers, make several row groups, none much over 8 MiB: a take is at most 1 KiB a frame.
    let lake = Lake::open(&tmp.path().join("lake")).unwrap();
    let sequences = lake.read_table("sequences").unwrap();
    let frame_counts = sequences.iter().map(|b| b.column_by_name("frame_count").unwrap().as_any().downcast_ref::<Int64Array>().unwrap().iter().flatten().max().unwrap_or(0));
    let longest = frame_counts.max().unwrap();
    let bound = (8 << 20) + longest * 1024;
    let mut groups = 0;
    for f in lake.table_files("motion_images").unwrap() {
        let reader = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(fs::File::open(&f).unwrap()).unwrap();
        for g in reader.metadata().row_groups() {
            assert!(g.compressed_size() <= bound, "{}: a row group of {} bytes, more than {bound}", f.display(), g.compressed_size());
            groups += 1;
        }
    }
    assert!(groups >= 4, "{groups} motion_images row groups for 33 MB");
}

#[test]
fn motion_images_cover_every_frame_of_every_mapped_take() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let s = index(&[common::sample_data()], &lake_dir, 2);
    let lake = Lake::open(&lake_dir).unwrap();
    let seqs = motionlake::lake::read::sequences(&lake).unwrap();
    let seq_batches = lake.read_table("sequences").unwrap();
    let status = strings(&seq_batches, "mapping_status");
    let ids = strings(&seq_batches, "sequence_id");
    let mapped: HashSet<String> = ids.iter().zip(&status).filter(|(_, st)| st.as_deref() == Some("mapped")).map(|(i, _)| i.clone().unwrap()).collect();
    assert_eq!(mapped.len() as u64, s.takes_mapped);
    let unmapped: Vec<_> = seqs.iter().filter(|q| q.ok && !mapped.contains(&q.sequence_id)).map(|q| q.source_path.as_str()).collect();
    assert_eq!(unmapped, ["sample_data/gltf/RiggedSimple.gltf"].map(|p| common::sample_data().parent().unwrap().join(p).to_string_lossy().replace('\\', "/")).iter().map(|s| s.as_str()).collect::<Vec<_>>());

    let images = lake.read_table("motion_images").unwrap();
    let mut per_take: HashMap<String, usize> = HashMap::new();
    for b in &images {
        let px = b.column_by_name("pixels").unwrap().as_any().downcast_ref::<arrow_array::BinaryArray>().unwrap();
        let local = b.column_by_name("local_positions").unwrap().as_any().downcast_ref::<ListArray>().unwrap();
        for i in 0..b.num_rows() {
            assert_eq!(px.value(i).len(), 224 * 3);
            assert_eq!(local.value_length(i), 57);
        }
    }
    for id in strings(&images, "sequence_id") {
        *per_take.entry(id.unwrap()).or_default() += 1;
    }
    for q in &seqs {
        if mapped.contains(&q.sequence_id) {
            assert_eq!(per_take.get(&q.sequence_id), Some(&q.frame_count), "{}", q.source_path);
        }
    }
    let maps = lake.read_table("joint_maps").unwrap();
    assert_eq!(rows(&maps), 19 * mapped.len());
    let canon = strings(&maps, "canonical_joint");
    assert_eq!(canon[0].as_deref(), Some("hips"));
    assert_eq!(canon[18].as_deref(), Some("right_foot"));

    // The image of a take read back equals the one the feature stage computes from the file.
    let walk = seqs.iter().find(|q| q.source_path.ends_with("16_27.bvh")).unwrap();
    let got = motionlake::lake::read::motion_image(&lake, &walk.sequence_id).unwrap().unwrap();
    let take = motionlake::decode::bvh::decode(&fs::read(common::sample_data().join("cmu/16_27.bvh")).unwrap(), &Default::default()).unwrap();
    let mapping = motionlake::features::map_take(&take.skeleton, &take.motion, None).unwrap();
    let pos = motionlake::features::canonical_positions(&take.skeleton, &take.motion, &mapping, &Default::default()).unwrap();
    let resampler = motionlake::features::Resampler::new(224).unwrap();
    let (want, _) = motionlake::features::motion_image(&pos, &motionlake::features::Scaling::PerTake, &resampler).unwrap();
    assert_eq!(got, want);
}

#[test]
fn no_images_skips_the_feature_stage() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let options = IndexOptions { jobs: 1, features: None, ..IndexOptions::default() };
    let s = index::run(&[common::sample_data().join("games105")], &lake_dir, &options, &ProgressBar::hidden()).unwrap();
    assert_eq!(s.takes_mapped + s.takes_unmapped, 0);
    let lake = Lake::open(&lake_dir).unwrap();
    assert_eq!(rows(&lake.read_table("motion_images").unwrap()), 0);
    assert!(strings(&lake.read_table("sequences").unwrap(), "mapping_status").iter().all(|m| m.is_none()));
}

#[test]
fn render_draws_the_image_with_one_strip_per_source() {
    let tmp = tempfile::tempdir().unwrap();
    let lake = tmp.path().join("lake");
    index(&[common::sample_data().join("cmu/16_27.bvh")], &lake, 1);
    let png_path = tmp.path().join("walk.png");
    let out = bin().args(["render", "--sequence", "16_27", "--px-per-frame", "2", "-o"]).arg(&png_path).arg("--lake").arg(&lake).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(fs::File::open(&png_path).unwrap()));
    let reader = decoder.read_info().unwrap();
    let info = reader.info();
    assert_eq!(info.width, 244 * 2);
    assert!(info.height > 224, "image plus legend");
    let missing = bin().args(["render", "--sequence", "no-such-take", "-o"]).arg(&png_path).arg("--lake").arg(&lake).output().unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("no take matches"));
}

#[test]
fn cli_exit_codes_and_json_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("in");
    fs::create_dir_all(&root).unwrap();
    fs::copy(common::sample_data().join("games105/run_forward.bvh"), root.join("ok.bvh")).unwrap();
    fs::write(root.join("bad.bvh"), "HIERARCHY\n").unwrap();
    let lake = tmp.path().join("lake");
    let out = bin().args(["index", "--quiet", "--json", "--lake"]).arg(&lake).arg(&root).output().unwrap();
    assert_eq!(out.status.code(), Some(0), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).expect("--json prints JSON");
    assert_eq!(json["files_failed"], 1);
    assert_eq!(json["takes"], 1);
    assert!(json["mb_per_s"].as_f64().unwrap() > 0.0);

    // --strict is a decoder setting (it refuses short files), so its first run reads every file again...
    let strict = bin().args(["index", "--quiet", "--strict", "--lake"]).arg(&lake).arg(&root).output().unwrap();
    assert_eq!(strict.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&strict.stdout).contains("1 failed"));
    // ...and the next finds them unchanged, with the bad one still counting.
    let strict = bin().args(["index", "--quiet", "--strict", "--lake"]).arg(&lake).arg(&root).output().unwrap();
    assert_eq!(strict.status.code(), Some(1));
    let human = String::from_utf8_lossy(&strict.stdout);
    assert!(human.contains("1 files that failed before") && human.contains("bad.bvh"), "unchanged bad files still count for --strict: {human}");
    let forced = bin().args(["index", "--quiet", "--strict", "--force", "--lake"]).arg(&lake).arg(&root).output().unwrap();
    assert_eq!(forced.status.code(), Some(1));
    let human = String::from_utf8_lossy(&forced.stdout);
    assert!(human.contains("1 failed") && human.contains("bad.bvh"), "--force reads it again: {human}");

    // A lake path that cannot be created is fatal.
    let blocker = tmp.path().join("file");
    fs::write(&blocker, "x").unwrap();
    let fatal = bin().args(["index", "--quiet", "--lake"]).arg(blocker.join("lake")).arg(&root).output().unwrap();
    assert_eq!(fatal.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&fatal.stderr).contains("error"));

    let missing = bin().args(["index", "--quiet", "--lake"]).arg(&lake).arg(tmp.path().join("nope")).output().unwrap();
    assert_eq!(missing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&missing.stderr).contains("does not exist"));
}

#[test]
fn typed_readers_give_back_what_the_decoder_produced() {
    let tmp = tempfile::tempdir().unwrap();
    let lake_dir = tmp.path().join("lake");
    let file = common::sample_data().join("cmu/16_27.bvh");
    index(&[file.clone()], &lake_dir, 1);
    let lake = Lake::open(&lake_dir).unwrap();
    let take = motionlake::decode::bvh::decode(&fs::read(&file).unwrap(), &Default::default()).unwrap();
    let want = motionlake::kinematics::world_positions(&take.skeleton, &take.motion);
    let seqs = motionlake::lake::read::sequences(&lake).unwrap();
    assert_eq!(seqs.len(), 1);
    assert!(seqs[0].ok);
    assert_eq!(seqs[0].frame_count, want.frame_count());
    assert!((seqs[0].fps - 120.0).abs() < 0.01, "{}", seqs[0].fps);
    let skels = motionlake::lake::read::skeletons(&lake).unwrap();
    assert_eq!(skels[&seqs[0].skeleton_id], take.skeleton);
    let got = motionlake::lake::read::positions(&lake, None).unwrap();
    assert_eq!(got[&seqs[0].sequence_id], want);
}

#[test]
fn dataset_ranges_from_one_lake_scale_another() {
    let tmp = tempfile::tempdir().unwrap();
    let train = tmp.path().join("train");
    index(&[common::sample_data().join("cmu")], &train, 2);
    let ranges = tmp.path().join("ranges.json");
    let out = bin().args(["ranges", "--lake"]).arg(&train).arg("-o").arg(&ranges).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_str(&fs::read_to_string(&ranges).unwrap()).unwrap();
    assert_eq!(r["takes"], 6);
    let lake = tmp.path().join("lake");
    let out = bin().args(["index", "-q", "--scaling", "dataset", "--ranges"]).arg(&ranges).arg("--lake").arg(&lake).arg(common::sample_data().join("games105")).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let seqs = Lake::open(&lake).unwrap().read_table("sequences").unwrap();
    assert!(strings(&seqs, "image_scaling").iter().all(|s| s.as_deref() == Some("dataset")));
    let mins = seqs[0].column_by_name("image_min").unwrap().as_any().downcast_ref::<ListArray>().unwrap().value(0);
    let mins = mins.as_any().downcast_ref::<arrow_array::Float64Array>().unwrap();
    assert!((mins.value(0) - r["min"][0].as_f64().unwrap()).abs() < 1e-6);
    // Dataset scaling without ranges, or ranges from another local frame, are usage errors.
    let bad = bin().args(["index", "-q", "--scaling", "dataset", "--lake"]).arg(&lake).arg(common::sample_data().join("games105")).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let bad = bin().args(["index", "-q", "--local-frame", "root", "--scaling", "dataset", "--ranges"]).arg(&ranges).arg("--lake").arg(&lake).arg(common::sample_data().join("games105")).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("frame"));
}

/// A BVH that declares one frame more than it holds is a take of its whole frames with a warning;
/// `--strict` refuses it (an error row, exit 1). The lake keeps what was there either way.
#[test]
fn a_file_one_frame_short_is_kept_with_a_warning_and_strict_refuses_it() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("in");
    fs::create_dir_all(&root).unwrap();
    let text = fs::read_to_string(common::sample_data().join("games105/walk_forward.bvh")).unwrap();
    let line = text.lines().find(|l| l.trim_start().starts_with("Frames:")).unwrap();
    let n: usize = line.trim_start()["Frames:".len()..].trim().parse().unwrap();
    fs::write(root.join("short.bvh"), text.replacen(line, &format!("Frames: {}", n + 1), 1)).unwrap();
    let lake_dir = tmp.path().join("lake");

    let lenient = bin().args(["index", "--quiet", "--lake"]).arg(&lake_dir).arg(&root).output().unwrap();
    assert_eq!(lenient.status.code(), Some(0), "{}", String::from_utf8_lossy(&lenient.stderr));
    let seqs = Lake::open(&lake_dir).unwrap().read_table("sequences").unwrap();
    assert_eq!(strings(&seqs, "status"), vec![Some("ok".to_string())]);
    let frames = seqs[0].column_by_name("frame_count").unwrap().as_any().downcast_ref::<Int64Array>().unwrap().value(0);
    assert_eq!(frames as usize, n);
    let warnings = seqs[0].column_by_name("warnings").unwrap().as_any().downcast_ref::<ListArray>().unwrap().value(0);
    let warnings = warnings.as_any().downcast_ref::<arrow_array::StringArray>().unwrap();
    assert_eq!(warnings.len(), 1);
    assert!(warnings.value(0).contains(&format!("declares {} frames", n + 1)) && warnings.value(0).contains(&format!("kept the {n} whole frames")), "{}", warnings.value(0));

    let strict = bin().args(["index", "--quiet", "--strict", "--lake"]).arg(&lake_dir).arg(&root).output().unwrap();
    assert_eq!(strict.status.code(), Some(1), "{}", String::from_utf8_lossy(&strict.stderr));
    let seqs = Lake::open(&lake_dir).unwrap().read_table("sequences").unwrap();
    assert_eq!(strings(&seqs, "status"), vec![Some("error".to_string())]);
    let e = strings(&seqs, "error")[0].clone().unwrap();
    assert!(e.contains("fewer values than declared"), "{e}");
}
