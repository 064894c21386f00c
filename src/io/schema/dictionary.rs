//! The data dictionary (`softgrain schema`, docs/data-dictionary.md, the report) from the
//! table declarations.

use super::*;
use arrow_schema::DataType;

/// The Arrow type as a reader sees it.
fn type_name(t: &DataType) -> String {
    match t {
        DataType::Dictionary(_, _) => "category".into(),
        DataType::Utf8 => "string".into(),
        DataType::Timestamp(_, _) => "timestamp[us, UTC]".into(),
        DataType::List(f) => format!("list<{}>", type_name(f.data_type())),
        other => other.to_string().to_lowercase(),
    }
}

fn markdown_columns(out: &mut String, cols: &[ColumnDef]) {
    out.push_str("| column | type | unit | meaning |\n|---|---|---|---|\n");
    for c in cols {
        let null = if c.nullable { ", nullable" } else { "" };
        out.push_str(&format!(
            "| `{}` | {}{null} | {} | {} |\n",
            c.name,
            type_name(&c.data_type),
            c.unit,
            c.doc.replace('|', "\\|")
        ));
    }
}

/// The data dictionary (`softgrain schema`): every table with every column's type, unit and
/// meaning, as Markdown.
pub fn markdown_dictionary() -> String {
    use crate::io::agg_schema::FitGroups;
    let mut s = String::from(
        "### Columns of every replica table\n\nEvery file under `data/` starts with these columns (identity, then every parameter of its replica):\n\n",
    );
    markdown_columns(&mut s, &replica_table_columns(Vec::new()));
    for t in DataTable::ALL.into_iter().rev() {
        s.push_str(&format!("\n### `data/{}/` ({})\n\n", t.name(), t.row()));
        markdown_columns(&mut s, &t.columns());
    }
    s.push_str("\n### Columns of every aggregate table\n\nEvery file under `agg/` starts with the grid point: `point`, then every parameter but `seed` (as above).\n");
    s.push_str("\n### Columns of the force groups\n\n`force_hist` and `tail_fits` continue with the force group:\n\n");
    markdown_columns(&mut s, &FitGroups::columns());
    for t in crate::io::agg_schema::AggTable::ALL {
        s.push_str(&format!(
            "\n### `agg/{}.parquet` ({})\n\n",
            t.name(),
            t.row()
        ));
        let own = t.columns();
        // the force groups' columns are listed once, above
        let skip = if t.has_groups() {
            FitGroups::columns().len()
        } else {
            0
        };
        markdown_columns(&mut s, &own[skip..]);
    }
    s
}
