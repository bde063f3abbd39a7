//! `motionlake eval --lake DIR --reference SOURCE --candidate SOURCE`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use motionlake::labels::eval;
use motionlake::labels::plot;
use motionlake::labels::table::SourceRef;
use motionlake::labels::vocab::{LabelMap, DEFAULT_MAP};

/// Compare two label sources: frame accuracy, edit score, F1@{10,25,50}, confusion matrix
///
/// The candidate (a prediction, the auto-labels, a second annotator) is scored against the
/// reference, after mapping both to the classes of --label-map. Reference frames that are
/// unlabelled or 'ignore' are not scored; candidate frames left unlabelled count as wrong.
///
/// Metrics, as in MS-TCN's evaluation:
///
///   frame accuracy   correct frames / scored frames, over all takes
///   edit             segmental edit score: 100 x (1 - Levenshtein distance between the segment
///                    class sequences / the longer one's length), averaged over takes
///   F1@10/25/50      a candidate segment is a hit when its IoU with an unmatched reference
///                    segment of the same class is at least 0.10/0.25/0.50; hits, misses and
///                    false alarms are summed over all takes before F1 = 2PR / (P + R)
///   per class        frame precision and recall
///   confusion        frames per (reference class, candidate class)
///   per take         each take's accuracy, edit and F1, worst first (--per-take)
///   per group        the same metrics over groups of takes (--group-by): where a model
///                    fails, by kind of motion, archive, rig or performer
///
/// Each is given for all classes and without 'none' (standing as background, not a segment).
///
/// The markdown report goes to stdout; --json prints the same numbers as JSON instead (with
/// --group-by: {"report": ..., "groups": [...]}).
///
/// Examples:
///
///   motionlake eval --lake lake --reference import:walks.csv --candidate auto:contact-v2 \
///       --label-map walk-3
///
///   motionlake eval --lake lake --reference import:walks.csv --candidate auto:contact-v2 \
///       --label-map walk-7 --confusion walk7.png --json
///
///   motionlake eval --lake lake --reference import:gt.csv --candidate segments:3c3b23a7
///
///   motionlake eval --lake lake --reference auto:contact-v1 --candidate 'segments:*' \
///       --label-map walk-3 --per-take 10 --group-by 'dataset-1_([a-z-]+)_'
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct EvalArgs {
    /// The lake to read: a lake directory, or a Delta lake (see --as-of).
    #[arg(long, value_name = "DIR|URL")]
    pub lake: PathBuf,

    #[allow(missing_docs)]
    #[command(flatten)]
    pub as_of: super::AsOfArg,

    /// The source taken as truth (e.g. import:walks.csv): a label source as `graph --source`
    /// names one (`segments:<model id>`, `labels:<source>`, or a labels source).
    #[arg(long, value_name = "SOURCE")]
    pub reference: String,

    /// The source being scored (e.g. auto:contact-v2, or segments:<model id>).
    #[arg(long, value_name = "SOURCE")]
    pub candidate: String,

    /// Read --reference as a source of this table, verbatim (for tables other than labels and
    /// segments with the labels columns).
    #[arg(long, value_name = "TABLE")]
    pub reference_table: Option<String>,

    /// Read --candidate as a source of this table, verbatim.
    #[arg(long, value_name = "TABLE")]
    pub candidate_table: Option<String>,

    /// Classes to compare in: a built-in map (walk-3, walk-7, mixed-3, mixed-5, mixed-6,
    /// mixed-10) or a TOML file.
    #[arg(long, value_name = "MAP", default_value = DEFAULT_MAP)]
    pub label_map: String,

    /// Only these takes (sequence_id or a unique part of "source_path clip"); repeatable.
    #[arg(long, value_name = "ID")]
    pub sequence: Vec<String>,

    /// Also list the N takes that score worst (frame accuracy, edit, F1 per take) [N: 20].
    /// The JSON report always has every take's scores (`per_take`).
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "20")]
    pub per_take: Option<usize>,

    /// Also score groups of takes: the first capture group of the regular expression PATTERN
    /// (else its whole match) on a take's "source_path clip" names its group; takes it does not
    /// match are in no group. 'dataset-1_([a-z-]+)_' groups Bandai Namco's takes by content,
    /// 'corpus/([a-z0-9]+)/' by archive.
    #[arg(long, value_name = "PATTERN")]
    pub group_by: Option<String>,

    /// Print the report as JSON instead of markdown.
    #[arg(long)]
    pub json: bool,

    /// Also draw the confusion matrix as a PNG here (rows = reference, as thesis Fig. 5.2).
    #[arg(long, value_name = "FILE")]
    pub confusion: Option<PathBuf>,
}

/// Runs `eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<ExitCode> {
    let lake = super::open_for_reading(&args.lake, &args.as_of)?;
    let map = LabelMap::load(&args.label_map)?;
    let only = super::labels::selected(&lake, &args.sequence)?;
    let source = |table: &Option<String>, spec: &str| table.as_ref().map_or_else(|| SourceRef::parse(spec), |t| SourceRef::in_table(t.clone(), spec));
    let (reference, candidate) = (source(&args.reference_table, &args.reference), source(&args.candidate_table, &args.candidate));
    let comparison = eval::Comparison::read(&lake, &reference, &candidate).context("reading the sources")?;
    let report = comparison.report(&map, only.as_ref()).context("evaluating")?;
    if let Some(path) = &args.confusion {
        let title = format!("{} vs {} ({})", report.candidate, report.reference, report.label_map);
        plot::confusion_canvas(&report.metrics.confusion, &report.metrics.classes, &title)
            .write_png(path)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let groups = match &args.group_by {
        Some(pattern) => Some(comparison.groups(&map, only.as_ref(), pattern).context("scoring groups")?),
        None => None,
    };
    if args.json {
        match &groups {
            Some(groups) => println!("{}", serde_json::to_string_pretty(&serde_json::json!({ "report": report, "groups": groups }))?),
            None => println!("{}", serde_json::to_string_pretty(&report)?),
        }
    } else {
        print!("{}", report.markdown());
        if let Some(n) = args.per_take {
            println!("\nThe {} worst takes (of {}):\n", n.min(report.per_take.len()), report.per_take.len());
            print!("{}", report.per_take_markdown(n));
        }
        if let (Some(groups), Some(pattern)) = (&groups, &args.group_by) {
            println!("\nBy group ('{pattern}'):\n");
            print!("{}", eval::groups_markdown(groups));
        }
        if let Some(path) = &args.confusion {
            println!("\nconfusion matrix: {}", path.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}
