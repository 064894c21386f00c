//! The HTML report of a real small dataset: valid HTML (no parse error of the WHATWG parser),
//! self-contained (no script, no external resource), byte-identical when made again, saying
//! what is missing before aggregation, and loaded in a real headless browser (Debian's
//! chromium) with no console error, no resource fetched besides the page, and a screenshot
//! that is not blank.

use crate::common;

use softgrain::aggregate::aggregate;
use softgrain::report::report;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The sweep of these tests.
fn sweep_text() -> String {
    common::small_sweep(
        r#"name = "morning"
description = "A small sweep for the report test"
seed = 5
seeds = 2"#,
        "p_l0 = [0.0, 10.0, 20.0, 30.0]\ncompress = 0.02",
        "[record]\nsnapshots_every = 1\nsnapshot_seeds = 1",
    )
}

fn dataset(tag: &str) -> PathBuf {
    common::run_sweep(&sweep_text(), "report", tag)
}

/// A dataset fitted at other cuts than the default: the report's summary and verdict table
/// and the P(f) figures quote the dataset's own cut (its `agg` provenance), with its rows.
#[test]
fn the_report_and_figures_quote_the_cut_the_dataset_was_fitted_at() {
    let dir = dataset("cuts");
    let mut opts = common::quick_aggregate(2);
    opts.fit.cuts = vec![0.5, 1.5];
    aggregate(&dir, &opts).unwrap();
    report(&dir).unwrap();
    let text = std::fs::read_to_string(dir.join("report.html")).unwrap();
    assert!(
        text.contains("Contact-force tails f/&lt;f&gt; &ge; 0.5,"),
        "the summary does not quote the smallest cut"
    );
    assert!(text.contains("<h2 id=\"verdicts\">Tail-fit verdicts</h2>\n<p>f/&lt;f&gt; &ge; 0.5,"));
    assert!(!text.contains("&ge; 1,"), "the default cut is quoted");
    // the verdict table has rows (fits at 0.5 exist), not the empty table of a missing cut
    let table = text.split("id=\"verdicts\"").nth(1).unwrap();
    assert!(table.matches("<tr><td>").count() >= 2, "no verdict rows");
    let files = softgrain::plot::charts::plot_dataset(
        &dir,
        &softgrain::plot::charts::PlotOptions {
            out_dir: Some(dir.join("plots")),
            ..Default::default()
        },
    )
    .unwrap();
    let pf = files
        .iter()
        .find(|f| {
            let n = f.file_name().unwrap().to_string_lossy();
            n.starts_with("pf_") && n != "pf_z.svg" && n.ends_with(".svg")
        })
        .expect("a P(f) figure");
    let svg = std::fs::read_to_string(pf).unwrap();
    assert!(
        svg.contains("fits at f/&lt;f&gt; &gt;= 0.5;"),
        "{} does not quote the cut",
        pf.display()
    );
    assert!(
        !svg.contains("&gt;= 1;"),
        "{} quotes the default cut",
        pf.display()
    );
}

/// The parse errors of the WHATWG HTML parser.
fn html_errors(text: &str) -> Vec<String> {
    use html5ever::tendril::TendrilSink;
    let dom = html5ever::parse_document(markup5ever_rcdom::RcDom::default(), Default::default())
        .one(text);
    dom.errors.iter().map(|e| e.to_string()).collect()
}

fn self_contained(text: &str) {
    for bad in ["<script", "<link", "<img", "<iframe", "@import", "url("] {
        assert!(!text.contains(bad), "the report has '{bad}'");
    }
    for attr in [" src=\"", " href=\""] {
        for part in text.split(attr).skip(1) {
            assert!(
                part.starts_with('#'),
                "external reference {attr}{}",
                &part[..part.len().min(40)]
            );
        }
    }
}

#[test]
fn the_report_is_valid_self_contained_and_deterministic() {
    let dir = dataset("ok");
    // before aggregation: it says so, and still reports the replicas and packings
    let p = report(&dir).unwrap();
    assert_eq!(p, dir.join("report.html"));
    let early = std::fs::read_to_string(&p).unwrap();
    assert!(
        early.contains("Not aggregated"),
        "the missing aggregate is not said"
    );
    assert!(early.contains("<td class=\"ok\">4</td>"), "4 done replicas");
    assert!(html_errors(&early).is_empty(), "{:?}", html_errors(&early));
    let opts = common::quick_aggregate(2);
    aggregate(&dir, &opts).unwrap();
    report(&dir).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    let errors = html_errors(&text);
    assert!(errors.is_empty(), "HTML parse errors: {errors:?}");
    self_contained(&text);
    for want in [
        "Sweep <code>morning</code>",
        "plan hash",
        "Packings at the highest pressure",
        "Against pressure",
        "Force distributions",
        "Tail-fit verdicts",
        "Data dictionary",
        "softgrain plot",
        "<th>verdict</th>",
    ] {
        assert!(text.contains(want), "the report has no '{want}'");
    }
    assert!(!text.contains("Not aggregated"));
    // two packings (one per grid point with snapshots), the curves, P(f) of both points, areas
    let svgs = text.matches("<svg").count();
    assert!(svgs >= 6, "{svgs} inline figures");
    // the verdict table has a row per grid point and P*l0 bin with tail fits (a bin where a
    // point had no contact has none), the summary one per friction and bin
    let tf = dir.join("agg").join("tail_fits.parquet");
    let t = softgrain::io::read::read_table(&tf).unwrap();
    let col = |n: &str| softgrain::aggregate::columns::strings(&t, n, &tf).unwrap();
    let num = |n: &str| softgrain::aggregate::columns::f64s(&t, n, &tf).unwrap();
    let (kind, norm, rule, model, fr) = (
        col("bin_kind"),
        col("normalisation"),
        col("f_min_rule"),
        col("model"),
        col("friction"),
    );
    let (fmin, pt, bin) = (num("f_min"), num("point"), num("bin_index"));
    let headline: Vec<usize> = (0..t.num_rows())
        .filter(|&i| {
            kind[i] == "p_l0"
                && norm[i] == "mean"
                && rule[i] == "fixed"
                && fmin[i] == 1.0
                && model[i] == "exp"
        })
        .collect();
    let points: BTreeSet<(i64, i64)> = headline
        .iter()
        .map(|&i| (pt[i] as i64, bin[i] as i64))
        .collect();
    let fr_bins: BTreeSet<(String, i64)> = headline
        .iter()
        .map(|&i| (fr[i].clone(), bin[i] as i64))
        .collect();
    assert!(points.len() >= 3 && fr_bins.len() >= 3, "{points:?}");
    let rows = text.split("<th>verdict</th>").nth(1).unwrap();
    let rows = rows
        .split("</table>")
        .next()
        .unwrap()
        .matches("<tr>")
        .count();
    assert_eq!(rows, points.len(), "a row per point and bin: {points:?}");
    // the answer first: the summary before any figure, with a line per friction and bin
    let summary = text.find("<section id=\"summary\">").expect("a summary");
    assert!(summary < text.find("<figure").unwrap());
    let block = &text[summary..text[summary..].find("</section>").unwrap() + summary];
    assert!(block.contains("preferred tail (replica clusters)") && block.contains("pooled test"));
    assert_eq!(
        block.matches("<tr>").count(),
        1 + fr_bins.len(),
        "header + a row per friction and bin: {fr_bins:?}"
    );
    // no stray rows from the dictionary's tables, no p-value printed at its bootstrap floor
    assert!(!text.contains("<td>---"), "stray table rows");
    assert!(
        !text.contains("<td>0.010</td>"),
        "a p-value at its floor printed as a value"
    );
    // the same dataset, the same bytes; no scratch files left behind
    report(&dir).unwrap();
    assert_eq!(std::fs::read_to_string(&p).unwrap(), text);
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(".report"))
        .collect();
    assert!(leftovers.is_empty());
    browser_check(&p);
    let _ = std::fs::remove_dir_all(dir);
}

/// Opens the page in headless chromium: a copy with an error listener (the only script) logs
/// any resource that fails, verbose logging shows every file the browser fetches, and the
/// screenshot must not be blank. Without chromium the check is skipped, unless
/// `SOFTGRAIN_REQUIRE_BROWSER` is set (CI sets it and installs chromium).
fn browser_check(page: &Path) {
    let Some(chromium) = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|b| {
            Command::new(b)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
    else {
        assert!(
            std::env::var_os("SOFTGRAIN_REQUIRE_BROWSER").is_none(),
            "SOFTGRAIN_REQUIRE_BROWSER is set but no chromium is installed"
        );
        eprintln!("warning: no chromium: the browser check of the report did not run");
        return;
    };
    let dir = page.parent().unwrap();
    let harness = dir.join("report-harness.html");
    let text = std::fs::read_to_string(page).unwrap();
    let listener = "<script>window.addEventListener('error', function (e) { console.error('load error: ' + (e.target && (e.target.src || e.target.href) || e.message)); }, true); window.addEventListener('load', function () { var r = document.getElementById('summary').getBoundingClientRect(); console.log('summary-layout ' + Math.round(r.bottom)); });</script>";
    std::fs::write(
        &harness,
        text.replacen("<head>", &format!("<head>{listener}"), 1),
    )
    .unwrap();
    let shot = dir.join("report-shot.png");
    let url = format!("file://{}", harness.canonicalize().unwrap().display());
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=1",
            "--window-size=1400,2000",
        ])
        .arg(format!("--screenshot={}", shot.display()))
        .arg(&url)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    let console: Vec<&str> = log
        .lines()
        .filter(|l| l.contains(":CONSOLE") && !l.contains("summary-layout"))
        .collect();
    assert!(console.is_empty(), "console messages: {console:?}");
    // the summary ends within the first screen of a 1400 x 900 window
    let bottom: f64 = log
        .lines()
        .find_map(|l| l.split("summary-layout ").nth(1))
        .and_then(|t| t.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no layout of the summary: {log}"));
    assert!(
        bottom <= 900.0,
        "the summary ends at {bottom} px, below the first screen"
    );
    let fetched: BTreeSet<&str> = log
        .lines()
        .filter_map(|l| l.split("FileURLLoader::Start: ").nth(1))
        .map(str::trim)
        .collect();
    assert!(
        fetched.iter().all(|f| *f == url),
        "resources fetched besides the page: {fetched:?}"
    );
    // not blank: many colours in the screenshot
    assert!(shot.exists(), "no screenshot: {log}");
    let (w, h, distinct) = common::png_stats(&shot);
    assert_eq!((w, h), (1400, 2000));
    assert!(distinct > 100, "blank screenshot: {distinct} colours");
    let _ = std::fs::remove_file(harness);
    let _ = std::fs::remove_file(shot);
}
