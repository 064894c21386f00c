//! The report's tail-fit sections: the summary on the first screen (per friction and pressure
//! bin, which tail the grid points prefer by replica clusters) and the verdict table per grid
//! point. Both read `agg/tail_fits` through its typed columns, the headline rows only.

use super::{ReportError, esc};
use crate::aggregate::fit::{FitStatus, INCONCLUSIVE, Model, gof_p_text};
use crate::aggregate::{HEADLINE_F_MIN, cuts_of, headline_cut};
use crate::io::agg_schema::{AggTable, BinKind, CutRule, FitGroups, Normalisation, TailFits};
use crate::io::read::AggFile;
use crate::sweep::{Plan, ReplicaJob};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// `agg/tail_fits` with every row's grid point (its first replica from the plan).
struct Fits<'a> {
    pt: Vec<usize>,
    job: Vec<Option<&'a ReplicaJob>>,
    g: FitGroups,
    t: TailFits,
    /// The cut the report quotes (the dataset's own, [`crate::aggregate::headline_cut`]).
    cut: f64,
}

impl<'a> Fits<'a> {
    fn read(dir: &Path, plan: &'a Plan) -> Result<Option<Fits<'a>>, ReportError> {
        let Some(f) = AggFile::open(dir, AggTable::TailFits)? else {
            return Ok(None);
        };
        let pt = f.points()?;
        let mut first: BTreeMap<usize, &ReplicaJob> = BTreeMap::new();
        for j in &plan.replicas {
            first.entry(j.point).or_insert(j);
        }
        Ok(Some(Fits {
            job: pt.iter().map(|p| first.get(p).copied()).collect(),
            pt,
            g: f.read()?,
            t: f.read()?,
            cut: headline_cut(&cuts_of(&f)).unwrap_or(HEADLINE_F_MIN),
        }))
    }

    /// A headline row: P*l0 bins, forces over the packing's mean, the quoted fixed cut (the
    /// cut the verdict table and the summary report).
    fn headline(&self, i: usize) -> bool {
        self.g.bin_kind[i] == BinKind::Pressure
            && self.g.normalisation[i] == Normalisation::Mean
            && self.t.f_min_rule[i] == CutRule::Fixed
            && (self.t.f_min[i] - self.cut).abs() < 1e-12
    }

    fn is(&self, i: usize, m: Model) -> bool {
        self.t.model[i].as_str() == m.name()
    }

    fn ok(&self, i: usize) -> bool {
        self.t.status[i] == FitStatus::Ok
    }

    fn friction(&self, i: usize) -> String {
        self.job[i].map_or_else(String::new, |j| j.scene.friction.name().to_string())
    }

    fn eps_l0(&self, i: usize) -> f64 {
        self.job[i].map_or(f64::NAN, |j| j.scene.eps_l0)
    }
}

fn num(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v:.3}"),
        _ => "-".into(),
    }
}

/// The first screen: what ran, what failed, and per friction and pressure bin which tail the
/// grid points prefer, how many agree, and what the replica-cluster intervals say.
pub(super) fn summary(
    h: &mut String,
    dir: &Path,
    plan: &Plan,
    st: &crate::io::dataset::StatusReport,
) -> Result<(), ReportError> {
    h.push_str("<section id=\"summary\">\n<h2>Summary</h2>\n");
    let _ = writeln!(
        h,
        "<p>{} replicas planned: <strong>{} done</strong>, <span class=\"{}\">{} failed</span>, {} pending, <span class=\"{}\">{} damaged</span>{}.</p>",
        st.planned,
        st.done,
        if st.failed > 0 { "bad" } else { "ok" },
        st.failed,
        st.pending,
        if st.damaged.is_empty() { "ok" } else { "bad" },
        st.damaged.len(),
        if st.failed > 0 {
            " (stop reasons under Replicas)"
        } else {
            ""
        }
    );
    let Some(f) = Fits::read(dir, plan)? else {
        h.push_str("<p class=\"missing\">Not aggregated: no tail fits yet (<code>softgrain results DIR</code>).</p>\n</section>\n");
        return Ok(());
    };
    // (friction, bin) -> rows of exp against its partner
    let mut groups: BTreeMap<(String, i32), Vec<usize>> = BTreeMap::new();
    for i in 0..f.pt.len() {
        if f.headline(i) && f.is(i, Model::EXP) {
            groups
                .entry((f.friction(i), f.g.bin_index[i]))
                .or_default()
                .push(i);
        }
    }
    if groups.is_empty() {
        let _ = writeln!(
            h,
            "<p>No tail fits at f/&lt;f&gt; &ge; {} over P*l0 bins.</p>\n</section>",
            f.cut
        );
        return Ok(());
    }
    let _ = write!(
        h,
        "<p>Contact-force tails f/&lt;f&gt; &ge; {}, exp against halfnorm, per grid point by replica clusters: a point prefers a tail when the 95% interval of Vuong's statistic, bootstrapped over whole replicas, excludes 0 (replicas, not contacts, are independent). <em>Replicas</em> counts the replicas whose own log-likelihood ratio favours the preferred tail. The pooled test takes every contact as independent and is shown for comparison only.</p>\n<table>\n<tr><th>friction</th><th>P*l0 bin</th><th>grid points</th><th>preferred tail (replica clusters)</th><th>points agreeing</th><th>replicas</th><th>pooled test (contacts as independent)</th></tr>\n",
        f.cut
    );
    for ((fr, _), rows) in &groups {
        summary_row(h, &f, fr, rows);
    }
    h.push_str("</table>\n<p>Per grid point in the verdict table below.</p>\n</section>\n");
    Ok(())
}

const NO_VERDICT: &str = "no verdict";
const SPLIT: &str = "split";

/// One friction and pressure bin of the summary: the exp rows of its grid points.
fn summary_row(h: &mut String, f: &Fits, fr: &str, rows: &[usize]) {
    let t = &f.t;
    let lo_p = rows
        .iter()
        .map(|&i| f.g.bin_lo[i])
        .fold(f64::INFINITY, f64::min);
    let hi_p = rows
        .iter()
        .map(|&i| f.g.bin_hi[i])
        .fold(f64::NEG_INFINITY, f64::max);
    let mut count: BTreeMap<&str, usize> = BTreeMap::new();
    for &i in rows {
        let v = match &t.cluster_verdict[i] {
            Some(v) if f.ok(i) => v.as_str(),
            _ => NO_VERDICT,
        };
        *count.entry(v).or_default() += 1;
    }
    let (best, n_best) = count
        .iter()
        .filter(|(v, _)| **v != NO_VERDICT)
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))
        .map_or((NO_VERDICT, 0), |(v, n)| (*v, *n));
    let tie = count
        .iter()
        .filter(|(v, n)| **v != NO_VERDICT && **n == n_best)
        .count()
        > 1;
    let best = if tie { SPLIT } else { best };
    let partner = rows
        .first()
        .map_or(Model::HALFNORM.name(), |&i| t.vs_model[i].as_str());
    // replicas whose own ratio favours the preferred tail (exp rows count those for exp)
    let (mut k_for, mut k_all) = (0i64, 0i64);
    for &i in rows {
        if let (Some(favour), Some(n)) = (t.rep_llr_favour[i], t.rep_llr_n[i]) {
            k_all += n;
            k_for += if best == partner { n - favour } else { favour };
        }
    }
    let replicas = if k_all == 0 || !(best == partner || best == Model::EXP.name()) {
        "-".to_string()
    } else {
        format!("{k_for} of {k_all}")
    };
    let mut pooled_count: BTreeMap<&str, usize> = BTreeMap::new();
    for &i in rows {
        if let Some(v) = &t.verdict[i]
            && f.ok(i)
        {
            *pooled_count.entry(v.as_str()).or_default() += 1;
        }
    }
    let pooled_text = pooled_count
        .iter()
        .map(|(v, n)| format!("{v} at {n}"))
        .collect::<Vec<_>>()
        .join(", ");
    let _ = writeln!(
        h,
        "<tr><td>{}</td><td>[{:.1}, {:.1})</td><td>{}</td><td><strong>{}</strong></td><td>{} of {}</td><td>{}</td><td>{}</td></tr>",
        esc(fr),
        lo_p,
        hi_p,
        rows.len(),
        esc(best),
        if best == SPLIT { 0 } else { n_best },
        rows.len(),
        esc(&replicas),
        esc(if pooled_text.is_empty() {
            "-"
        } else {
            &pooled_text
        })
    );
}

/// The tail-fit verdicts per grid point and pressure bin at the quoted cut.
pub(super) fn verdicts(h: &mut String, dir: &Path, plan: &Plan) -> Result<(), ReportError> {
    let Some(f) = Fits::read(dir, plan)? else {
        return Ok(());
    };
    let (g, t) = (&f.g, &f.t);
    let _ = write!(
        h,
        "<h2 id=\"verdicts\">Tail-fit verdicts</h2>\n<p>f/&lt;f&gt; &ge; {}, per grid point and P*l0 bin: the better of exp and halfnorm by replica clusters (the 95% interval of Vuong's statistic, bootstrapped over whole replicas, excludes 0; z &lt; 0 favours halfnorm), the replicas whose own log-likelihood ratio favours exp, the pooled statistic and its verdict (every contact taken as independent: for comparison only), the exp fit's goodness-of-fit p, and cexp's beta. <em>inconclusive</em> where the data do not decide.</p>\n<table>\n<tr><th>point</th><th>friction</th><th>E</th><th>P*l0 bin</th><th>tail contacts</th><th>exp vs</th><th>95% cluster interval of z</th><th>verdict</th><th>replicas for exp</th><th>pooled z</th><th>pooled verdict</th><th>exp GoF p</th><th>cexp beta</th><th>status</th></tr>\n",
        f.cut
    );
    let mut rows: Vec<usize> = (0..f.pt.len())
        .filter(|&i| f.headline(i) && f.is(i, Model::EXP))
        .collect();
    rows.sort_by_key(|&i| (f.pt[i], g.bin_index[i]));
    for i in rows {
        let cexp = (0..f.pt.len()).find(|&j| {
            f.headline(j)
                && f.is(j, Model::CEXP)
                && f.pt[j] == f.pt[i]
                && g.bin_index[j] == g.bin_index[i]
        });
        let verdict = t.cluster_verdict[i].as_ref().map(|v| v.as_str());
        let class = match verdict {
            Some(v) if v != INCONCLUSIVE => " class=\"ok\"",
            _ => "",
        };
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>[{:.1}, {:.1})</td><td>{}</td><td>{}</td><td>[{}, {}]</td><td{class}>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            f.pt[i],
            esc(&f.friction(i)),
            f.eps_l0(i),
            g.bin_lo[i],
            g.bin_hi[i],
            t.n_tail[i],
            esc(t.vs_model[i].as_str()),
            num(t.vuong_norm_lo[i]),
            num(t.vuong_norm_hi[i]),
            esc(verdict.unwrap_or("-")),
            match (t.rep_llr_favour[i], t.rep_llr_n[i]) {
                (Some(k), Some(n)) if n > 0 => format!("{k} of {n}"),
                _ => "-".into(),
            },
            num(t.vuong_r_norm[i]),
            esc(t.verdict[i].as_ref().map_or("-", |v| v.as_str())),
            esc(&gof_p_text(t.gof_p[i], t.n_boot[i])),
            cexp.map_or("-".into(), |j| if f.ok(j) {
                num(t.p2[j])
            } else {
                esc(t.status[j].name())
            }),
            esc(t.status[i].name()),
        );
    }
    h.push_str("</table>\n");
    Ok(())
}
