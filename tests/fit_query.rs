//! `softgrain fit` on data: a dataset's table, directories and glob patterns of Parquet files,
//! `--where` conditions and `--by` groups. A group's fits depend only on its own rows (not on the
//! file layout, other groups or the thread count), and bad queries are refused by name.

use crate::common;

use arrow_array::Array;
use softgrain::aggregate::columns::{f64s, strings};
use softgrain::aggregate::fit::{FitSpec, ValidFitSpec};
use softgrain::aggregate::query::{Clusters, FitQuery, QueryFit, Source, fit_sources, resolve};
use softgrain::io::IoError;
use softgrain::io::read::read_table;
use softgrain::runner::{Progress, RunOptions, run_plan};
use softgrain::sweep::Plan;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// The sweep of these tests.
fn sweep_text() -> String {
    common::small_sweep(
        r#"name = "fitq"
seed = 5
seeds = 3"#,
        "p_l0 = [0.0, 10.0, 20.0, 30.0]",
        "",
    )
}

fn run(out: &Path, shard: Option<(usize, usize)>) {
    let plan = Plan::from_str(&sweep_text(), Path::new("fitq.toml")).unwrap();
    let mut o = RunOptions::new(out);
    o.shard = shard;
    o.progress = Progress::Quiet;
    run_plan(&plan, &o).unwrap();
}

fn spec() -> ValidFitSpec {
    FitSpec {
        n_boot: 10,
        n_cluster_boot: 10,
        min_tail: 20,
        ..Default::default()
    }
    .check()
    .unwrap()
}

fn query(filters: &[&str], by: &[&str]) -> FitQuery {
    FitQuery {
        column: "f".into(),
        clusters: Clusters::Auto,
        normalize: true,
        filters: filters.iter().map(|f| f.parse().unwrap()).collect(),
        by: by.iter().map(|s| s.to_string()).collect(),
        skip_damaged: false,
    }
}

fn fit(sources: &[PathBuf], q: &FitQuery) -> Result<QueryFit, IoError> {
    let s = resolve(sources)?;
    fit_sources(&s, q, &spec(), Progress::Quiet, Duration::from_secs(30))
}

/// The rows of the group whose key prints as `key`.
fn group<'a>(f: &'a QueryFit, key: &str) -> &'a softgrain::aggregate::query::GroupFit {
    f.groups
        .iter()
        .find(|g| {
            g.key
                .iter()
                .map(|k| k.to_string())
                .collect::<Vec<_>>()
                .join(",")
                == key
        })
        .unwrap_or_else(|| panic!("no group {key}"))
}

#[test]
fn fits_on_a_dataset_filter_group_and_do_not_depend_on_layout_or_other_groups() {
    let (a, b) = (
        common::tmp_dir("fitq", "one"),
        common::tmp_dir("fitq", "sharded"),
    );
    run(&a, None);
    run(&b, Some((0, 2)));
    run(&b, Some((1, 2)));
    let table = a.join("data").join("contacts");
    assert_eq!(
        resolve(std::slice::from_ref(&table)).unwrap(),
        vec![Source::Table {
            dataset: a.clone(),
            table: softgrain::io::schema::DataTable::Contacts
        }]
    );

    // two groups, clustered by replica, with the rows read counted
    let all = fit(
        std::slice::from_ref(&table),
        &query(&["p_l0>=20"], &["friction"]),
    )
    .unwrap();
    assert_eq!(all.cluster_column.as_deref(), Some("replica_id"));
    assert_eq!(all.groups.len(), 2);
    assert!(
        all.rows_kept < all.rows_read,
        "the condition drops the P*l0 = 10 rows"
    );
    for g in &all.groups {
        assert_eq!(g.clusters, 3, "three seeds per friction");
        assert!(g.n > 20, "the test needs contacts: {}", g.n);
        assert!(
            g.rows
                .iter()
                .any(|r| r.status == softgrain::tails::FitStatus::Ok)
        );
        assert!(g.rows.iter().all(|r| r.n_replicas <= 3));
    }
    // a group's rows do not change when a condition removes the other group
    let high = fit(
        std::slice::from_ref(&table),
        &query(&["friction=high", "p_l0 >= 20"], &["friction"]),
    )
    .unwrap();
    assert_eq!(high.groups.len(), 1);
    assert_eq!(group(&high, "high").rows, group(&all, "high").rows);
    // nor with the layout of the files (two shards, other commits) or the thread count
    let other = fit(
        &[b.join("data").join("contacts")],
        &query(&["p_l0>=20"], &["friction"]),
    )
    .unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let one = pool
        .install(|| {
            fit(
                std::slice::from_ref(&table),
                &query(&["p_l0>=20"], &["friction"]),
            )
        })
        .unwrap();
    for g in &all.groups {
        let k = g.key[0].to_string();
        assert_eq!(group(&other, &k).rows, g.rows, "{k}: sharded dataset");
        assert_eq!(group(&one, &k).rows, g.rows, "{k}: one thread");
    }
    // two grouping columns: text and numeric
    let two = fit(
        std::slice::from_ref(&table),
        &query(&[], &["friction", "p_l0"]),
    )
    .unwrap();
    assert_eq!(
        two.groups.len(),
        6,
        "2 frictions x the 3 pressures with contacts"
    );
    let zero_at_30 = group(&two, "zero,30");
    assert!(zero_at_30.n > 0);
    // numbers compare equal to 12 significant digits
    let exact = fit(std::slice::from_ref(&table), &query(&["p_l0=20"], &[])).unwrap();
    let near = fit(
        std::slice::from_ref(&table),
        &query(&["p_l0=20.00000000000001"], &[]),
    )
    .unwrap();
    assert_eq!(exact.rows_kept, near.rows_kept);
    assert!(exact.rows_kept > 0 && exact.rows_kept < all.rows_kept);
    assert!(fit(std::slice::from_ref(&table), &query(&["p_l0=20.001"], &[])).is_err());

    // Parquet files written elsewhere: one file per friction in a directory, read by directory
    // and by pattern, give the dataset's fits
    let export = common::tmp_dir("fitq", "export");
    std::fs::create_dir_all(export.join("nested")).unwrap();
    for (g, name) in [("high", "high.parquet"), ("zero", "nested/zero.parquet")] {
        let mut rows = Vec::new();
        let d =
            softgrain::io::dataset::Dataset::open(&a, softgrain::io::store::Verify::Quick).unwrap();
        d.for_each(
            &[softgrain::io::schema::DataTable::Contacts],
            false,
            |_, bs| {
                let b = &bs[&softgrain::io::schema::DataTable::Contacts];
                let p = Path::new("x");
                let fr = strings(b, "friction", p).unwrap();
                let keep: Vec<bool> = fr.iter().map(|f| f == g).collect();
                let mask = arrow_array::BooleanArray::from(keep);
                rows.push(arrow_select::filter::filter_record_batch(b, &mask).unwrap());
                Ok(())
            },
        )
        .unwrap();
        let joined = arrow_select::concat::concat_batches(&rows[0].schema(), &rows).unwrap();
        softgrain::io::tables::write_parquet(&export.join(name), &joined, "{}").unwrap();
    }
    let by_dir = fit(
        std::slice::from_ref(&export),
        &query(&["p_l0>=20"], &["friction"]),
    )
    .unwrap();
    let pattern = export.join("**").join("*.parquet");
    let by_glob = fit(&[pattern], &query(&["p_l0>=20"], &["friction"])).unwrap();
    for g in &all.groups {
        let k = g.key[0].to_string();
        assert_eq!(group(&by_dir, &k).rows, g.rows, "{k}: directory of files");
        assert_eq!(group(&by_glob, &k).rows, g.rows, "{k}: glob pattern");
    }

    // the command: the long table starts with the --by columns, with their types
    let out = a.join("fits.parquet");
    let st = Command::new(env!("CARGO_BIN_EXE_softgrain"))
        .args(["fit"])
        .arg(&table)
        .args([
            "--column",
            "f",
            "--normalize",
            "--where",
            "p_l0>=20",
            "--by",
            "friction,eps_l0",
            "--n-boot",
            "10",
            "--n-cluster-boot",
            "10",
            "--min-tail",
            "20",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert!(stdout.contains("[friction=high eps_l0=300]"), "{stdout}");
    // the replica-cluster evidence comes before the pooled test, which is labelled as pooled
    let header = stdout
        .lines()
        .find(|l| l.contains("f_min") && l.contains("model"))
        .expect("a header line");
    let at = |s: &str| {
        header
            .find(s)
            .unwrap_or_else(|| panic!("no '{s}' in {header}"))
    };
    assert!(at("cluster 95% of z") < at("replicas") && at("replicas") < at("verdict"));
    assert!(at("verdict") < at("pooled z") && at("pooled z") < at("pooled verdict"));
    assert!(
        stdout
            .lines()
            .any(|l| l.contains(" exp ") && l.contains(" for ")),
        "no replica count on an exp row: {stdout}"
    );
    let t = read_table(&out).unwrap();
    let names: Vec<String> = t
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert_eq!(&names[..3], ["friction", "eps_l0", "f_min"]);
    assert_eq!(
        t.schema().field(1).data_type(),
        &arrow_schema::DataType::Float64
    );
    let fr = strings(&t, "friction", &out).unwrap();
    let n_high = all.groups[0].rows.len();
    assert_eq!(t.num_rows(), 2 * n_high);
    assert!(fr[..n_high].iter().all(|f| f == "high"));
    assert!(fr[n_high..].iter().all(|f| f == "zero"));
    let p1 = f64s(&t, "p1", &out).unwrap();
    let want: Vec<f64> = all.groups[0]
        .rows
        .iter()
        .map(|r| r.p1.unwrap_or(f64::NAN))
        .collect();
    for (x, y) in p1[..n_high].iter().zip(&want) {
        assert!(x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()));
    }
    assert!(t.column(0).null_count() == 0);

    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
    let _ = std::fs::remove_dir_all(&export);
}

#[test]
fn bad_queries_are_refused_by_name() {
    let a = common::tmp_dir("fitq", "bad");
    run(&a, None);
    let table = a.join("data").join("contacts");
    let err = |q: FitQuery| {
        fit(std::slice::from_ref(&table), &q)
            .unwrap_err()
            .to_string()
    };
    let e = err(query(&["nope=1"], &[]));
    assert!(
        e.contains("no column 'nope'") && e.contains("friction"),
        "{e}"
    );
    let e = err(query(&[], &["nope"]));
    assert!(e.contains("no column 'nope'"), "{e}");
    let e = err(query(&["friction<high"], &[]));
    assert!(e.contains("only = and !="), "{e}");
    let e = err(query(&["p_l0>=lots"], &[]));
    assert!(e.contains("'lots' is not a number"), "{e}");
    let e = err(query(&["p_l0>1000"], &[]));
    assert!(
        e.contains("no row of the") && e.contains("p_l0>1000"),
        "{e}"
    );
    let mut q = query(&[], &[]);
    q.column = "friction".into();
    let e = err(q);
    assert!(e.contains("is text, not a number"), "{e}");
    let mut q = query(&[], &[]);
    q.clusters = Clusters::Column("nope".into());
    let e = err(q);
    assert!(e.contains("no column 'nope'"), "{e}");
    // a dataset itself names its tables; missing paths and empty patterns are errors
    let e = resolve(std::slice::from_ref(&a)).unwrap_err().to_string();
    assert!(
        e.contains("name one of its tables") && e.contains("data/contacts"),
        "{e}"
    );
    assert!(resolve(&[a.join("missing.parquet")]).is_err());
    let e = resolve(&[a.join("*.nothing")]).unwrap_err().to_string();
    assert!(e.contains("no file matches"), "{e}");
    // conditions that do not parse
    for bad in ["friction", "=high", "p_l0>=", " != 3"] {
        assert!(
            bad.parse::<softgrain::aggregate::query::Filter>().is_err(),
            "{bad}"
        );
    }
    let f: softgrain::aggregate::query::Filter = "p_l0 >= 60".parse().unwrap();
    assert_eq!(f.to_string(), "p_l0>=60");
    // the command exits non-zero with the message, and writes no output file
    let out = a.join("fits.parquet");
    let st = Command::new(env!("CARGO_BIN_EXE_softgrain"))
        .arg("fit")
        .arg(&table)
        .args([
            "--column",
            "f",
            "--where",
            "friction<high",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("only = and !="));
    assert!(!out.exists());
    let st = Command::new(env!("CARGO_BIN_EXE_softgrain"))
        .args(["fit", "x.parquet", "--column", "f", "--where", "oops"])
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("COLUMN OP VALUE"));
    let _ = std::fs::remove_dir_all(&a);
}
