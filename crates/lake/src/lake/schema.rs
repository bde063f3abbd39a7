//! Table schemas, read from `schemas/<table>.toml`: the single source of truth for columns.
//!
//! The TOML files are compiled into the binary, and the Arrow schema every writer uses is built
//! from them, so documentation and files cannot drift apart.

use std::sync::Arc;

use arrow_schema::{DataType, Field, Schema, SchemaRef};
use serde::Deserialize;

/// The table of a model's predicted segments: `segments` writes it, and since it has the label
/// columns, `labels` reads its models as label sources.
pub const SEGMENTS_TABLE: &str = "segments";

/// The schema files, embedded at build time: (table name, TOML text).
pub const SCHEMA_FILES: &[(&str, &str)] = &[
    ("sequences", include_str!("../../../../schemas/sequences.toml")),
    ("skeletons", include_str!("../../../../schemas/skeletons.toml")),
    ("frames", include_str!("../../../../schemas/frames.toml")),
    ("motion_images", include_str!("../../../../schemas/motion_images.toml")),
    ("joint_maps", include_str!("../../../../schemas/joint_maps.toml")),
    ("labels", include_str!("../../../../schemas/labels.toml")),
    ("segments", include_str!("../../../../schemas/segments.toml")),
    ("frame_predictions", include_str!("../../../../schemas/frame_predictions.toml")),
    ("graph_nodes", include_str!("../../../../schemas/graph_nodes.toml")),
    ("graph_edges", include_str!("../../../../schemas/graph_edges.toml")),
    ("graph_clips", include_str!("../../../../schemas/graph_clips.toml")),
    ("runs", include_str!("../../../../schemas/runs.toml")),
    ("manifest", include_str!("../../../../schemas/manifest.toml")),
];

/// One table as described by its schema file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableSchema {
    /// Table name; also the directory name under the lake.
    pub name: String,
    /// What one row is.
    pub description: String,
    /// Columns that identify a row.
    pub key: Vec<String>,
    /// Columns in file order.
    #[serde(rename = "column")]
    pub columns: Vec<ColumnSchema>,
}

/// One column of a table.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ColumnSchema {
    /// Column name.
    pub name: String,
    /// Type spelling: utf8, int32, int64, float32, float64, bool, or list<T> of those.
    #[serde(rename = "type")]
    pub type_name: String,
    /// Whether nulls may appear.
    pub nullable: bool,
    /// Unit of the values, where they have one.
    #[serde(default)]
    pub unit: Option<String>,
    /// Meaning of the column.
    pub description: String,
}

/// A schema file that does not parse or names an unknown type.
#[derive(Debug, thiserror::Error)]
pub enum SchemaError {
    /// The TOML is malformed.
    #[error("schemas/{table}.toml: {source}")]
    Toml {
        /// Table whose file failed.
        table: String,
        /// The parser's message.
        source: toml::de::Error,
    },
    /// A column type that has no Arrow mapping.
    #[error("schemas/{table}.toml: column '{column}' has unknown type '{type_name}'")]
    UnknownType {
        /// Table whose file failed.
        table: String,
        /// The column.
        column: String,
        /// The unknown spelling.
        type_name: String,
    },
    /// No schema file for a table name.
    #[error("no schema for table '{0}'")]
    NoSuchTable(String),
}

/// Parses a type spelling into an Arrow type. List items are non-null.
pub fn parse_type(spelling: &str) -> Option<DataType> {
    let s = spelling.trim();
    if let Some(inner) = s.strip_prefix("list<").and_then(|r| r.strip_suffix('>')) {
        return Some(DataType::List(Arc::new(list_item(parse_type(inner)?))));
    }
    Some(match s {
        "utf8" => DataType::Utf8,
        "int32" => DataType::Int32,
        "int64" => DataType::Int64,
        "float32" => DataType::Float32,
        "float64" => DataType::Float64,
        "bool" => DataType::Boolean,
        "binary" => DataType::Binary,
        _ => return None,
    })
}

/// The item field every list column uses.
pub fn list_item(data_type: DataType) -> Field {
    Field::new("item", data_type, false)
}

impl TableSchema {
    /// Parses one schema file.
    pub fn parse(table: &str, text: &str) -> Result<TableSchema, SchemaError> {
        let schema: TableSchema = toml::from_str(text).map_err(|source| SchemaError::Toml { table: table.to_string(), source })?;
        for c in &schema.columns {
            if parse_type(&c.type_name).is_none() {
                return Err(SchemaError::UnknownType {
                    table: table.to_string(),
                    column: c.name.clone(),
                    type_name: c.type_name.clone(),
                });
            }
        }
        Ok(schema)
    }

    /// The embedded schema of a table.
    pub fn load(table: &str) -> Result<TableSchema, SchemaError> {
        // Parsed once per process: an index run loads the same tables in every stage and commit.
        static PARSED: [std::sync::OnceLock<TableSchema>; SCHEMA_FILES.len()] = [const { std::sync::OnceLock::new() }; SCHEMA_FILES.len()];
        let n = SCHEMA_FILES.iter().position(|(name, _)| *name == table).ok_or_else(|| SchemaError::NoSuchTable(table.to_string()))?;
        if let Some(schema) = PARSED[n].get() {
            return Ok(schema.clone());
        }
        let schema = TableSchema::parse(table, SCHEMA_FILES[n].1)?;
        Ok(PARSED[n].get_or_init(|| schema).clone())
    }

    /// The Arrow schema writers use and files must match.
    pub fn arrow(&self) -> SchemaRef {
        let fields: Vec<Field> = self
            .columns
            .iter()
            .map(|c| {
                // parse() already proved every type spelling valid.
                let data_type = parse_type(&c.type_name).unwrap_or(DataType::Null);
                Field::new(&c.name, data_type, c.nullable)
            })
            .collect();
        Arc::new(Schema::new(fields))
    }
}
