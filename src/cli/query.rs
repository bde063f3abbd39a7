//! `motionlake query --lake DIR "SQL"`

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, ValueEnum};
use motionlake::lake::schema::{TableSchema, SCHEMA_FILES};
use motionlake::labels::selection::SelectedSegment;
use motionlake::lake::Lake;
use polars::prelude::{AnyValue, CsvWriter, DataFrame, DataType, Field, IntoLazy, JsonFormat, JsonWriter, LazyFrame, ParquetWriter, PlRefPath, PolarsError, ScanArgsParquet, Schema, SerWriter};
use polars::sql::SQLContext;

use super::EXIT_FATAL;

/// Answer a question about the lake in SQL
///
/// Every published table is registered under its own name (sequences, frames, motion_images,
/// joint_maps, skeletons, manifest, labels, segments, frame_predictions, graph_nodes,
/// graph_edges, graph_clips, runs), read lazily from the current snapshot, so only the columns
/// and row groups the query needs are read. The dialect is polars' SQL: SELECT with joins,
/// GROUP BY, window functions, CTEs and the usual functions. Columns are documented in
/// schemas/<table>.toml.
///
/// Output: an aligned table on the terminal (default), or CSV, JSON, newline-delimited JSON or
/// Parquet with --format; -o writes a file instead (atomically: the file appears complete).
///
/// Exit status: 0 on success, 2 when the query is wrong (the message names the unknown table
/// or column and lists what exists) or the lake cannot be read.
///
/// Examples:
///
///   motionlake query --lake lake "SELECT primitive, count(*) AS n FROM segments GROUP BY primitive ORDER BY n DESC"
///
///   motionlake query --lake lake --format csv -o takes.csv "SELECT source_path, frame_count, fps FROM sequences"
///
///   motionlake query --lake lake --tables
///
///   motionlake query --lake s3://studio-mocap/lake --as-of 2026-12-24 "SELECT count(*) FROM segments"
#[derive(Debug, Args)]
#[command(verbatim_doc_comment)]
pub struct QueryArgs {
    /// The lake to query: a lake directory, or a Delta lake (see --as-of).
    #[arg(long, value_name = "DIR|URL")]
    pub lake: PathBuf,

    #[allow(missing_docs)]
    #[command(flatten)]
    pub as_of: super::AsOfArg,

    /// The SQL statement.
    #[arg(value_name = "SQL", required_unless_present = "tables")]
    pub sql: Option<String>,

    /// Output format.
    #[arg(long, short = 'f', value_enum, default_value = "table")]
    pub format: OutputFormat,

    /// Write the result to FILE instead of standard output (required for parquet).
    #[arg(long, short = 'o', value_name = "FILE")]
    pub output: Option<PathBuf>,

    /// Rows the aligned table shows at most (0 shows all); other formats write every row.
    #[arg(long, value_name = "N", default_value_t = 50)]
    pub max_rows: usize,

    /// List the tables, their row counts and columns, and exit.
    #[arg(long)]
    pub tables: bool,
}

/// `--format` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum OutputFormat {
    /// Columns aligned for reading on a terminal.
    Table,
    /// Comma-separated values with a header row.
    Csv,
    /// One JSON array of row objects.
    Json,
    /// One JSON object per line.
    Ndjson,
    /// A Parquet file (needs -o).
    Parquet,
}

/// Polars' type for a schema file's column type.
fn polars_type(spelling: &str) -> Option<DataType> {
    Some(match spelling {
        "utf8" => DataType::String,
        "bool" => DataType::Boolean,
        "int32" => DataType::Int32,
        "int64" => DataType::Int64,
        "float32" => DataType::Float32,
        "float64" => DataType::Float64,
        "binary" => DataType::Binary,
        s => DataType::List(Box::new(polars_type(s.strip_prefix("list<")?.strip_suffix('>')?)?)),
    })
}

/// An empty frame with the table's columns, for a table that has no part files yet.
fn empty_table(name: &str) -> Option<LazyFrame> {
    let schema = TableSchema::load(name).ok()?;
    let fields = schema.columns.iter().map(|c| Some(Field::new(c.name.as_str().into(), polars_type(&c.type_name)?))).collect::<Option<Vec<_>>>()?;
    Some(DataFrame::empty_with_schema(&Schema::from_iter(fields)).lazy())
}

/// Registers every table of the lake's current snapshot; returns the names.
fn register(lake: &Lake, ctx: &mut SQLContext) -> anyhow::Result<Vec<String>> {
    let mut names: Vec<String> = lake.published_tables()?;
    for (name, _) in SCHEMA_FILES {
        if !names.iter().any(|n| n == name) {
            names.push(name.to_string());
        }
    }
    names.sort();
    let mut registered = Vec::new();
    for name in names {
        let files = lake.table_files(&name)?;
        let frame = if files.is_empty() {
            match empty_table(&name) {
                Some(f) => f,
                None => continue,
            }
        } else {
            let paths: Vec<PlRefPath> = files.iter().map(|p| PlRefPath::new(p.to_string_lossy().as_ref())).collect();
            let args = ScanArgsParquet { glob: false, ..ScanArgsParquet::default() };
            LazyFrame::scan_parquet_files(paths.into(), args).with_context(|| format!("reading table {name}"))?
        };
        ctx.register(&name, frame);
        registered.push(name);
    }
    Ok(registered)
}

/// One cell as text for the aligned table.
fn cell(v: &AnyValue) -> String {
    match v {
        AnyValue::Null => "null".into(),
        AnyValue::String(s) => s.to_string(),
        AnyValue::StringOwned(s) => s.to_string(),
        AnyValue::Float64(x) => float(*x),
        AnyValue::Float32(x) => float(f64::from(*x)),
        AnyValue::Binary(b) => format!("<{} bytes>", b.len()),
        AnyValue::BinaryOwned(b) => format!("<{} bytes>", b.len()),
        other => other.to_string(),
    }
}

fn float(x: f64) -> String {
    if x.is_finite() && x != 0.0 && (x.abs() < 1e-4 || x.abs() >= 1e12) {
        format!("{x:.4e}")
    } else {
        let s = format!("{x:.4}");
        let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
        if s == "-0" { "0".into() } else { s }
    }
}

fn numeric(dtype: &DataType) -> bool {
    dtype.is_primitive_numeric()
}

/// Writes `df` as an aligned table: a header, a rule, right-aligned numbers, at most `max_rows` rows.
fn write_table(df: &DataFrame, max_rows: usize, out: &mut dyn Write) -> anyhow::Result<()> {
    const MAX_CELL: usize = 60;
    let shown = if max_rows == 0 { df.height() } else { df.height().min(max_rows) };
    let columns = df.columns();
    let mut grid: Vec<Vec<String>> = Vec::new();
    for column in columns {
        let series = column.as_materialized_series();
        let mut cells = vec![column.name().to_string()];
        for i in 0..shown {
            let mut text = cell(&series.get(i)?);
            if text.chars().count() > MAX_CELL {
                text = text.chars().take(MAX_CELL - 1).collect::<String>() + "…";
            }
            cells.push(text);
        }
        grid.push(cells);
    }
    let widths: Vec<usize> = grid.iter().map(|c| c.iter().map(|s| s.chars().count()).max().unwrap_or(0)).collect();
    let right: Vec<bool> = columns.iter().map(|c| numeric(c.dtype())).collect();
    for row in 0..=shown {
        let mut line = String::new();
        for (c, cells) in grid.iter().enumerate() {
            let pad = widths[c] - cells[row].chars().count();
            if c > 0 {
                line.push_str("  ");
            }
            if right[c] {
                line.push_str(&" ".repeat(pad));
                line.push_str(&cells[row]);
            } else {
                line.push_str(&cells[row]);
                if c + 1 < grid.len() {
                    line.push_str(&" ".repeat(pad));
                }
            }
        }
        writeln!(out, "{line}")?;
        if row == 0 {
            let rule: Vec<String> = widths.iter().map(|w| "─".repeat(*w)).collect();
            writeln!(out, "{}", rule.join("  "))?;
        }
    }
    let more = df.height() - shown;
    if more > 0 {
        writeln!(out, "… {more} more rows ({} in all; --max-rows 0 shows all, --format csv writes all)", df.height())?;
    } else {
        writeln!(out, "({} row{})", df.height(), if df.height() == 1 { "" } else { "s" })?;
    }
    Ok(())
}

fn write_result(df: &mut DataFrame, format: OutputFormat, max_rows: usize, out: &mut dyn Write) -> anyhow::Result<()> {
    match format {
        OutputFormat::Table => write_table(df, max_rows, out)?,
        OutputFormat::Csv => CsvWriter::new(out).include_header(true).finish(df).context("writing CSV (list columns cannot be CSV; use --format json or parquet)")?,
        OutputFormat::Json => JsonWriter::new(out).with_json_format(JsonFormat::Json).finish(df).context("writing JSON")?,
        OutputFormat::Ndjson => JsonWriter::new(out).with_json_format(JsonFormat::JsonLines).finish(df).context("writing JSON lines")?,
        OutputFormat::Parquet => {
            ParquetWriter::new(out).finish(df).context("writing Parquet")?;
        }
    }
    Ok(())
}

/// Writes through a temporary file renamed into place, so a failed query leaves no half file.
fn write_file(path: &Path, df: &mut DataFrame, format: OutputFormat, max_rows: usize) -> anyhow::Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "out".into());
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    let result = (|| -> anyhow::Result<()> {
        let mut file = std::io::BufWriter::new(std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?);
        write_result(df, format, max_rows, &mut file)?;
        file.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The lake's tables, their row counts and columns.
fn list_tables(lake: &Lake, ctx: &mut SQLContext, names: &[String]) -> anyhow::Result<()> {
    let _ = lake;
    println!("{:<18} {:>12}  columns", "table", "rows");
    for name in names {
        let lf = ctx.execute(&format!("SELECT count(*) AS n FROM \"{name}\""))?;
        let n = lf.collect()?.column("n")?.get(0)?.extract::<u64>().unwrap_or(0);
        let schema = ctx.execute(&format!("SELECT * FROM \"{name}\" LIMIT 0"))?.collect()?;
        let cols: Vec<String> = schema.get_column_names().iter().map(|c| c.to_string()).collect();
        println!("{name:<18} {n:>12}  {}", cols.join(", "));
    }
    Ok(())
}

/// Runs `motionlake query`.
pub fn run(args: QueryArgs) -> anyhow::Result<ExitCode> {
    if args.format == OutputFormat::Parquet && args.output.is_none() {
        eprintln!("motionlake: error: --format parquet needs -o FILE");
        return Ok(ExitCode::from(EXIT_FATAL));
    }
    // One published version for every table of the query, while writers publish new ones.
    let lake = super::open_for_reading(&args.lake, &args.as_of)?;
    let mut ctx = SQLContext::new();
    let names = register(&lake, &mut ctx)?;
    if args.tables {
        list_tables(&lake, &mut ctx, &names)?;
        return Ok(ExitCode::SUCCESS);
    }
    let sql = args.sql.as_deref().unwrap_or_default();
    let result = ctx.execute(sql).and_then(|lf| lf.collect());
    let mut df = match result {
        Ok(df) => df,
        Err(e) => {
            eprintln!("motionlake: error: {}", explain(&e, &names));
            return Ok(ExitCode::from(EXIT_FATAL));
        }
    };
    match &args.output {
        Some(path) => write_file(path, &mut df, args.format, args.max_rows)?,
        None => {
            let stdout = std::io::stdout();
            let mut out = std::io::BufWriter::new(stdout.lock());
            write_result(&mut df, args.format, args.max_rows, &mut out)?;
            if args.format == OutputFormat::Json {
                writeln!(out)?;
            }
            out.flush()?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The polars error, plus what the user needs next: the tables there are, or where columns are documented.
fn explain(e: &PolarsError, tables: &[String]) -> String {
    let text = e.to_string();
    let lower = text.to_lowercase();
    if lower.contains("relation") || lower.contains("table") && lower.contains("not found") {
        format!("{text}\n  tables in this lake: {}", tables.join(", "))
    } else if lower.contains("not found") || lower.contains("column") {
        format!("{text}\n  columns are listed by `motionlake query --tables` and described in schemas/<table>.toml")
    } else {
        text
    }
}

/// Runs `sql` over the lake and reads each result row as a [`SelectedSegment`], for the commands
/// that take `--query` (view, clips).
///
/// The result must have `sequence_id`, `start_frame` and `end_frame` (any `segments` or `labels`
/// row does); `primitive`, `confidence` and `model_id` or `source` are read when present. More
/// rows than `limit` is an error that names `limit_flag`, so a forgotten WHERE does not write a
/// page of every segment in the archive.
pub fn select_segments(lake: &Lake, sql: &str, limit: usize, limit_flag: &str) -> anyhow::Result<Vec<SelectedSegment>> {
    let mut ctx = SQLContext::new();
    let names = register(lake, &mut ctx)?;
    let df = ctx.execute(sql).and_then(|lf| lf.collect()).map_err(|e| anyhow::anyhow!("--query: {}", explain(&e, &names)))?;
    let have: Vec<String> = df.get_column_names().iter().map(|c| c.to_string()).collect();
    let missing: Vec<&str> = ["sequence_id", "start_frame", "end_frame"].into_iter().filter(|c| !have.iter().any(|h| h == c)).collect();
    if !missing.is_empty() {
        anyhow::bail!("--query must return the columns sequence_id, start_frame and end_frame (as `SELECT * FROM segments …` does); it lacks {} and returned: {}", missing.join(", "), have.join(", "));
    }
    if df.height() > limit {
        anyhow::bail!("--query selected {} segments, more than the limit of {limit}; narrow it (WHERE, LIMIT) or raise {limit_flag}", df.height());
    }
    let text = |name: &str| -> anyhow::Result<Option<Vec<Option<String>>>> {
        let Ok(c) = df.column(name) else { return Ok(None) };
        let c = c.cast(&DataType::String).with_context(|| format!("--query: column {name} is not text"))?;
        Ok(Some(c.str()?.iter().map(|v| v.map(str::to_string)).collect()))
    };
    let frame = |name: &str| -> anyhow::Result<Vec<Option<i64>>> {
        let c = df.column(name)?.cast(&DataType::Int64).with_context(|| format!("--query: column {name} is not a frame number"))?;
        Ok(c.i64()?.iter().collect())
    };
    let ids = text("sequence_id")?.unwrap_or_default();
    let (starts, ends) = (frame("start_frame")?, frame("end_frame")?);
    let primitives = text("primitive")?;
    let sources = match text("model_id")? {
        Some(s) => Some(s),
        None => text("source")?,
    };
    let confidences: Option<Vec<Option<f64>>> = match df.column("confidence") {
        Ok(c) => Some(c.cast(&DataType::Float64).context("--query: column confidence is not a number")?.f64()?.iter().collect()),
        Err(_) => None,
    };
    let mut rows = Vec::with_capacity(df.height());
    for i in 0..df.height() {
        let (Some(id), Some(start), Some(end)) = (ids[i].clone(), starts[i], ends[i]) else {
            anyhow::bail!("--query: row {} has a null sequence_id, start_frame or end_frame", i + 1);
        };
        let frame = |v: i64| usize::try_from(v).map_err(|_| anyhow::anyhow!("--query: row {}: frame {v} is negative", i + 1));
        rows.push(SelectedSegment {
            sequence_id: id,
            start_frame: frame(start)?,
            end_frame: frame(end)?,
            primitive: primitives.as_ref().and_then(|p| p[i].clone()),
            confidence: confidences.as_ref().and_then(|c| c[i]),
            source: sources.as_ref().and_then(|s| s[i].clone()),
        });
    }
    motionlake::labels::selection::check(&rows, &motionlake::lake::read::sequences_by_id(lake)?)?;
    Ok(rows)
}
