//! A lake table's schema file as a Delta schema.
//!
//! Built from `schemas/<table>.toml`, the same source the Parquet writers use, so the Delta
//! schema and the part files cannot disagree. Column descriptions travel as Delta column
//! comments, which Spark and Databricks show.

use deltalake_core::kernel::{ArrayType, DataType, StructField, StructType};
use motionlake_lake::lake::schema::TableSchema;

/// The Delta type of a schema file's type spelling (`None` for one the schema parser would
/// have refused).
pub fn delta_type(spelling: &str) -> Option<DataType> {
    if let Some(item) = spelling.strip_prefix("list<").and_then(|s| s.strip_suffix('>')) {
        // Items are never null (`schema::list_item`).
        return Some(DataType::Array(Box::new(ArrayType::new(delta_type(item)?, false))));
    }
    Some(match spelling {
        "utf8" => DataType::STRING,
        "binary" => DataType::BINARY,
        "bool" => DataType::BOOLEAN,
        "int32" => DataType::INTEGER,
        "int64" => DataType::LONG,
        "float32" => DataType::FLOAT,
        "float64" => DataType::DOUBLE,
        _ => return None,
    })
}

/// The columns of a table as Delta fields, in file order, each with its description as comment.
pub fn delta_fields(schema: &TableSchema) -> Vec<StructField> {
    schema
        .columns
        .iter()
        .map(|c| {
            // The schema parser accepted only spellings `delta_type` knows.
            let data_type = delta_type(&c.type_name).unwrap_or(DataType::STRING);
            StructField::new(c.name.clone(), data_type, c.nullable).with_metadata([("comment", c.description.clone())])
        })
        .collect()
}

/// The whole table as a Delta struct type.
pub fn delta_schema(schema: &TableSchema) -> Result<StructType, deltalake_core::DeltaTableError> {
    Ok(StructType::try_new(delta_fields(schema))?)
}

/// Whether two schemas have the same columns (names, types, nullability), ignoring comments.
pub fn same_columns(a: &StructType, b: &StructType) -> bool {
    let shape = |s: &StructType| s.fields().map(|f| (f.name().clone(), f.data_type().clone(), f.is_nullable())).collect::<Vec<_>>();
    shape(a) == shape(b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use motionlake_lake::lake::schema::SCHEMA_FILES;

    #[test]
    fn every_lake_table_has_a_delta_schema_with_its_columns_in_order() {
        for (name, _) in SCHEMA_FILES {
            let schema = TableSchema::load(name).unwrap();
            let delta = delta_schema(&schema).unwrap();
            let names: Vec<&str> = delta.fields().map(|f| f.name().as_str()).collect();
            let expected: Vec<&str> = schema.columns.iter().map(|c| c.name.as_str()).collect();
            assert_eq!(names, expected, "{name}");
            for c in &schema.columns {
                assert!(delta_type(&c.type_name).is_some(), "{name}.{}: {} has no Delta type", c.name, c.type_name);
            }
        }
    }

    #[test]
    fn lists_become_arrays_of_non_null_items() {
        let t = delta_type("list<float32>").unwrap();
        assert_eq!(t, DataType::Array(Box::new(ArrayType::new(DataType::FLOAT, false))));
        assert_eq!(delta_type("list<nope>"), None);
    }
}
