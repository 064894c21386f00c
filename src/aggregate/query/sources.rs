//! The sources of a fit: Parquet files, directories of them, glob patterns, or a dataset's
//! table.

use super::*;
use crate::io::IoError;
use crate::io::schema::DataTable;
use std::path::{Path, PathBuf};

/// Where rows come from.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A Parquet file (written by softgrain or anything else).
    File(PathBuf),
    /// A table of a softgrain dataset (`DIR/data/<table>`): its finished replicas, compacted and
    /// staged, each checked against the hash recorded when it was written.
    Table {
        /// The dataset directory.
        dataset: PathBuf,
        /// The table.
        table: DataTable,
    },
}

/// The sources that `paths` name: a file; a directory (every `*.parquet` under it, in name
/// order); a dataset table directory `DIR/data/<table>`; or a glob pattern (`*`, `?`, `[..]`,
/// `**`). A dataset directory itself is refused with the names of its tables.
pub fn resolve(paths: &[PathBuf]) -> Result<Vec<Source>, IoError> {
    let mut out = Vec::new();
    for p in paths {
        if p.exists() {
            resolve_path(p, &mut out)?;
            continue;
        }
        let text = p.to_string_lossy();
        if !text.contains(['*', '?', '[']) {
            return Err(IoError::Read {
                path: p.clone(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            });
        }
        let matches =
            glob::glob(&text).map_err(|e| format_err(p, format!("not a valid pattern: {e}")))?;
        let mut found: Vec<PathBuf> = Vec::new();
        for m in matches {
            let m = m.map_err(|e| IoError::Read {
                path: e.path().to_path_buf(),
                source: std::io::Error::other(e.error().to_string()),
            })?;
            found.push(m);
        }
        if found.is_empty() {
            return Err(format_err(p, "no file matches this pattern".into()));
        }
        found.sort();
        for m in &found {
            resolve_path(m, &mut out)?;
        }
    }
    Ok(out)
}

fn dataset_table(dir: &Path) -> Option<(PathBuf, DataTable)> {
    let name = dir.file_name()?.to_str()?;
    let data = dir.parent()?;
    if data.file_name()? != "data" {
        return None;
    }
    let root = data.parent()?;
    if !root.join("_plan.json").is_file() {
        return None;
    }
    let table = DataTable::ALL.into_iter().find(|t| t.name() == name)?;
    Some((root.to_path_buf(), table))
}

fn resolve_path(p: &Path, out: &mut Vec<Source>) -> Result<(), IoError> {
    if p.is_file() {
        out.push(Source::File(p.to_path_buf()));
        return Ok(());
    }
    if p.join("_plan.json").is_file() {
        let names: Vec<String> = DataTable::ALL
            .iter()
            .map(|t| p.join("data").join(t.name()).display().to_string())
            .collect();
        return Err(format_err(
            p,
            format!(
                "a softgrain dataset: name one of its tables ({})",
                names.join(", ")
            ),
        ));
    }
    if let Some((dataset, table)) = dataset_table(p) {
        out.push(Source::Table { dataset, table });
        return Ok(());
    }
    let mut files = Vec::new();
    let mut stack = vec![p.to_path_buf()];
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|e| IoError::Read {
            path: d.clone(),
            source: e,
        })?;
        for e in rd {
            let e = e.map_err(|e| IoError::Read {
                path: d.clone(),
                source: e,
            })?;
            let path = e.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|x| x == "parquet") {
                files.push(path);
            }
        }
    }
    if files.is_empty() {
        return Err(format_err(p, "no .parquet file in this directory".into()));
    }
    files.sort();
    out.extend(files.into_iter().map(Source::File));
    Ok(())
}
