//! `softgrain aggregate`, `fit`, `accuracy` and `schema`: the analysis commands.

use super::*;
use crate::cli::args::{AccuracyArgs, AggregateArgs, FitFileArgs, SchemaArgs};
use crate::params::Scenario;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// `softgrain aggregate`.
pub fn aggregate(a: AggregateArgs) -> Result<()> {
    if let Some(f) = &a.onset {
        crate::params::registry::check_fractions(f)
            .map_err(|m| anyhow::anyhow!("'--onset': {m}"))?;
    }
    let opts = crate::aggregate::AggregateOptions {
        fit: a.fit.spec()?.spec().clone(),
        p_bins: a.p_bins,
        z_bin_width: a.z_bin_width,
        skip_damaged: a.skip_damaged,
        allow_partial: a.allow_partial,
        include_flagged_k: a.include_flagged_k,
        include_unconverged: a.include_unconverged,
        onset: a.onset.clone(),
        out: match &a.out {
            Some(o) => Some(aggregate_out(o)?),
            None => None,
        },
        progress: a.progress.mode().0,
        log_interval: a.progress.mode().1,
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let r = crate::aggregate::aggregate(&a.dir, &opts)
        .with_context(|| format!("aggregating {}", a.dir.display()))?;
    crate::logln!(
        "[softgrain] aggregated {} replicas ({} skipped: failed, missing or damaged; {} damaged), {} contacts ({} zero-force dropped), {} records that ran out of relax.max_steps {}, in {:.1} s, peak memory {}",
        r.replicas,
        r.skipped,
        r.damaged,
        r.contacts,
        r.zero_contacts,
        r.unconverged_records,
        if opts.include_unconverged {
            "included (--include-unconverged)"
        } else {
            "left out (--include-unconverged uses them)"
        },
        t.elapsed().as_secs_f64(),
        peak_memory()
    );
    for f in &r.files {
        crate::outln!("{}", f.display());
    }
    Ok(())
}

/// The directory `aggregate --out` replaces: new, empty, or an earlier aggregate (it holds
/// the aggregate's checksums), never a directory of other files.
fn aggregate_out(o: &Path) -> Result<PathBuf> {
    if let Ok(mut rd) = std::fs::read_dir(o)
        && rd.next().is_some()
        && !o.join(crate::io::dataset::AGG_CHECKSUMS).exists()
    {
        bail!(
            "--out {}: the directory holds other files; `aggregate` replaces its --out directory as a whole, so give a new or empty one, or an earlier aggregate",
            o.display()
        );
    }
    if o.exists() && !o.is_dir() {
        bail!("--out {}: not a directory", o.display());
    }
    if let Some(p) = o.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(p).with_context(|| format!("creating {}", p.display()))?;
    }
    Ok(o.to_path_buf())
}

/// `softgrain fit`.
pub fn fit(a: FitFileArgs) -> Result<()> {
    use crate::aggregate::query::{Clusters, FitQuery};
    if let Some(out) = &a.out {
        // a FIFO, a device or a link is refused before any work
        crate::io::store::check_output(out)?;
    }
    let spec = a.fit.spec()?;
    let sources = crate::aggregate::query::resolve(&a.sources)?;
    let q = FitQuery {
        column: a.column.clone(),
        clusters: match a.cluster.as_deref() {
            None => Clusters::Auto,
            Some("none") => Clusters::None,
            Some(c) => Clusters::Column(c.to_string()),
        },
        normalize: a.normalize,
        filters: a.filters.clone(),
        by: a.by.clone(),
        skip_damaged: a.skip_damaged,
    };
    let (progress, interval) = a.progress.mode();
    let t = std::time::Instant::now();
    let r = crate::aggregate::query::fit_sources(&sources, &q, &spec, progress, interval)?;
    let names: Vec<String> = a.sources.iter().map(|p| p.display().to_string()).collect();
    crate::outln!(
        "'{}' from {} ({} source{}): {} rows read, {} kept{}; clusters: {}; {} group{} in {:.1} s",
        a.column,
        names.join(" "),
        sources.len(),
        if sources.len() == 1 { "" } else { "s" },
        r.rows_read,
        r.rows_kept,
        if r.damaged_skipped > 0 {
            format!(", {} damaged replicas skipped", r.damaged_skipped)
        } else {
            String::new()
        },
        r.cluster_column
            .as_deref()
            .unwrap_or("none (each sample its own)"),
        r.groups.len(),
        if r.groups.len() == 1 { "" } else { "s" },
        t.elapsed().as_secs_f64()
    );
    for g in &r.groups {
        let key: Vec<String> =
            r.by.iter()
                .zip(&g.key)
                .map(|(b, k)| format!("{}={k}", b.name))
                .collect();
        crate::outln!();
        crate::outln!(
            "{}{} samples ({} non-finite dropped), {} clusters",
            if key.is_empty() {
                String::new()
            } else {
                format!("[{}] ", key.join(" "))
            },
            g.n,
            g.dropped,
            g.clusters
        );
        print_fits(&g.rows);
    }
    if let Some(out) = &a.out {
        let filters: Vec<String> = a.filters.iter().map(|f| f.to_string()).collect();
        let prov = crate::io::provenance(serde_json::json!({ "fit_of": names, "column": a.column, "where": filters, "by": a.by, "cluster": r.cluster_column, "normalize": a.normalize, "fit": spec.spec().provenance() })).to_string();
        crate::io::tables::write_parquet(out, &crate::aggregate::query::batch(&r), &prov)?;
        crate::logln!("wrote {}", out.display());
    }
    Ok(())
}

/// The table of one group's tail fits.
fn print_fits(rows: &[crate::io::agg_schema::TailFitsRow]) {
    crate::outln!(
        "{:>7} {:>7} {:>9} {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8} {:>9} {:>9} {:>19} {:>10} {:>12} {:>26} {:>14}",
        "f_min",
        "rule",
        "model",
        "n",
        "p1",
        "p1_se",
        "p2",
        "p2_se",
        "loglik",
        "d_aic",
        "ks_d",
        "gof_p",
        "vs",
        "cluster 95% of z",
        "replicas",
        "verdict",
        "pooled z / lr p",
        "pooled verdict"
    );
    let o = |x: Option<f64>| x.map_or_else(|| "-".into(), |v| format!("{v:.4}"));
    for r in rows {
        let cmp = match (r.vuong_r_norm, r.nested_lr_p) {
            (Some(z), _) => format!(
                "pooled z={z:.2} p={}",
                r.vuong_p.map(|p| format!("{p:.2e}")).unwrap_or_default()
            ),
            (None, Some(p)) => format!("lr p={p:.2e}"),
            _ => "-".into(),
        };
        // the replica-cluster evidence first: a bootstrap over replicas of the normalised
        // statistic, and how many replicas favour this model on their own; the pooled test
        // treats correlated contacts as independent
        let cluster = match (r.vuong_norm_lo, r.vuong_norm_hi) {
            (Some(lo), Some(hi)) => format!("[{lo:.2}, {hi:.2}]"),
            _ => "-".into(),
        };
        let replicas = match (r.rep_llr_favour, r.rep_llr_n) {
            (Some(k), Some(n)) if n > 0 => format!("{k}/{n} for"),
            _ => "-".into(),
        };
        fn cat(c: &Option<crate::io::schema::Cat>) -> &str {
            c.as_ref().map_or("-", |v| v.0.as_str())
        }
        let ok = r.status == crate::tails::FitStatus::Ok;
        crate::outln!(
            "{:>7.3} {:>7} {:>9} {:>6} {:>10} {:>10} {:>10} {:>10} {:>12} {:>8} {:>8} {:>9} {:>9} {:>19} {:>10} {:>12} {:>26} {:>14}",
            r.f_min,
            r.f_min_rule,
            r.model,
            r.n_tail,
            o(r.p1),
            o(r.p1_se),
            o(r.p2),
            o(r.p2_se),
            o(r.loglik),
            o(r.d_aic),
            o(r.ks_d),
            crate::aggregate::fit::gof_p_text(r.gof_p, r.n_boot),
            r.vs_model,
            cluster,
            replicas,
            if ok {
                cat(&r.cluster_verdict)
            } else {
                r.status.name()
            },
            cmp,
            if ok { cat(&r.verdict) } else { r.status.name() }
        );
    }
}

/// `softgrain accuracy`.
pub fn accuracy(a: AccuracyArgs) -> Result<()> {
    use crate::accuracy::{accuracy, default_scene, markdown, save, summarise};
    let sc = match &a.scene {
        Some(p) => Scenario::from_file(p)?,
        None => {
            let (scene, protocol) = default_scene();
            Scenario {
                scene,
                protocol,
                relax: Default::default(),
            }
        }
    };
    crate::io::check_writable(&a.out)?;
    let seeds: Vec<u64> = (1..=a.seeds).collect();
    let t = std::time::Instant::now();
    let (mode, interval) = a.progress.mode();
    let meter = crate::progress::Meter::new("accuracy", 0, mode, interval);
    let rows = accuracy(&sc.scene, &sc.protocol, &sc.relax, &seeds, a.quick, &meter);
    meter.finish();
    crate::logln!(
        "[softgrain] accuracy: {} runs in {:.1} s",
        rows.len(),
        t.elapsed().as_secs_f64()
    );
    crate::out!("{}", markdown(&summarise(&rows)));
    let prov = crate::io::provenance(
        serde_json::json!({ "scene": sc.scene, "protocol": sc.protocol, "relax": sc.relax, "seeds": seeds }),
    );
    for p in save(&a.out, &rows, &prov)? {
        crate::logln!("wrote {}", p.display());
    }
    Ok(())
}

/// `softgrain schema`.
pub fn schema(a: SchemaArgs) -> Result<()> {
    if let Some(dir) = &a.dir {
        let p = dir.join("_schema.json");
        let text =
            std::fs::read_to_string(&p).with_context(|| format!("reading {}", p.display()))?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("parsing {}", p.display()))?;
        crate::outln!(
            "dataset {}: sweep '{}', plan hash {}, softgrain {} (commit {}), physics version {}\n",
            dir.display(),
            v["sweep"].as_str().unwrap_or("?"),
            v["plan_hash"].as_str().unwrap_or("?"),
            v["engine_version"].as_str().unwrap_or("?"),
            v["git_commit"].as_str().unwrap_or("?"),
            v["physics_version"]
        );
    }
    crate::out!("{}", crate::io::schema::markdown_dictionary());
    Ok(())
}
