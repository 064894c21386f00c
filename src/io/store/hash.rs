//! Hashes of the store: file checksums, a content hash of rows independent of their encoding,
//! and a hash of everything a reader gets from a file's schema.

use super::super::read;
use super::commit::CommitFile;
use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int32Type, Int64Type, TimestampMicrosecondType};
use arrow_array::{Array, RecordBatch};
use arrow_schema::DataType;
use sha2::{Digest, Sha256};
use std::path::Path;

/// Hex SHA-256 of bytes.
pub fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A hash of the values of rows `range` of a batch: every column's name, then every value in
/// a canonical form (integers and floats by their bits, text by its bytes, categoricals by their
/// text, nulls marked), so that it does not depend on the file's encoding. Timing columns are
/// included: a flipped byte anywhere is found.
pub fn content_hash(b: &RecordBatch, range: std::ops::Range<usize>) -> String {
    let mut h = Sha256::new();
    for (f, c) in b.schema().fields().iter().zip(b.columns()) {
        h.update(f.name().as_bytes());
        h.update([0u8]);
        let c = c.slice(range.start, range.len());
        let null = |h: &mut Sha256, i: usize| {
            let is_null = c.is_null(i);
            h.update([u8::from(is_null)]);
            is_null
        };
        match c.data_type() {
            DataType::Int32 => {
                let a = c.as_primitive::<Int32Type>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_le_bytes());
                    }
                }
            }
            DataType::Int64 => {
                let a = c.as_primitive::<Int64Type>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_le_bytes());
                    }
                }
            }
            DataType::Float64 => {
                let a = c.as_primitive::<Float64Type>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_bits().to_le_bytes());
                    }
                }
            }
            DataType::Timestamp(_, _) => {
                let a = c.as_primitive::<TimestampMicrosecondType>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update(a.value(i).to_le_bytes());
                    }
                }
            }
            DataType::Boolean => {
                let a = c.as_boolean();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        h.update([u8::from(a.value(i))]);
                    }
                }
            }
            DataType::Utf8 => {
                let a = c.as_string::<i32>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        let v = a.value(i);
                        h.update((v.len() as u64).to_le_bytes());
                        h.update(v.as_bytes());
                    }
                }
            }
            DataType::Dictionary(k, v) if **k == DataType::Int32 && **v == DataType::Utf8 => {
                let d = c.as_dictionary::<Int32Type>();
                let values = d.values().as_string::<i32>();
                for i in 0..d.len() {
                    if !null(&mut h, i) {
                        let v = values.value(d.keys().value(i) as usize);
                        h.update((v.len() as u64).to_le_bytes());
                        h.update(v.as_bytes());
                    }
                }
            }
            DataType::List(f) if f.data_type() == &DataType::Float64 => {
                let a = c.as_list::<i32>();
                for i in 0..a.len() {
                    if !null(&mut h, i) {
                        let v = a.value(i);
                        let v = v.as_primitive::<Float64Type>();
                        h.update((v.len() as u64).to_le_bytes());
                        for x in v.iter() {
                            match x {
                                None => h.update([0u8]),
                                Some(x) => {
                                    h.update([1u8]);
                                    h.update(x.to_bits().to_le_bytes());
                                }
                            }
                        }
                    }
                }
            }
            other => h.update(format!("unhashed type {other}").as_bytes()),
        }
    }
    h.finalize()
        .iter()
        .take(16)
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// Checks the schema of commit file `f` at `p` against its record (files recorded without one
/// pass); the error says what differs.
pub fn check_schema(p: &Path, f: &CommitFile) -> Result<(), String> {
    let Some(want) = &f.schema else {
        return Ok(());
    };
    let schema = read::read_schema(p).map_err(|e| format!("unreadable: {e}"))?;
    if schema_hash(&schema) != *want {
        return Err(
            "its column names, types, units or provenance differ from what was written".into(),
        );
    }
    Ok(())
}

/// SHA-256 of everything a reader gets from a file besides its values: every field's name,
/// type, nullability and metadata, and the schema's metadata (keys sorted).
pub fn schema_hash(s: &arrow_schema::Schema) -> String {
    let mut h = Sha256::new();
    // (metadata iterates in key order)
    let sorted = |m: &arrow_schema::Metadata| {
        m.iter()
            .map(|(k, v)| format!("{k:?}={v:?};"))
            .collect::<String>()
    };
    for f in s.fields() {
        h.update(
            format!(
                "{:?}|{:?}|{}|{}\n",
                f.name(),
                f.data_type(),
                f.is_nullable(),
                sorted(f.metadata())
            )
            .as_bytes(),
        );
    }
    h.update(sorted(s.metadata()).as_bytes());
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}
