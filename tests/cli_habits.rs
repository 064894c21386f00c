//! The binary as a command-line tool: `run` ends with the results and names the report (and
//! makes them again only when the data changed), every command survives a reader that closes
//! the pipe (`| head -c 1`) with the exit code it would have had, and every `softgrain` command
//! in README.md parses as written.

use crate::common;
use std::path::Path;
use std::process::{Command, Output, Stdio};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softgrain"))
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// Runs `args` with stdout a pipe whose reader is gone: its exit code and stderr.
fn closed_pipe(args: &[&str]) -> (Option<i32>, String) {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let o = bin()
        .args(args)
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    (o.status.code(), stderr(&o))
}

#[test]
fn run_ends_with_the_results_and_closed_pipes_keep_exit_codes() {
    let d = common::tmp_dir("habits", "pipe");
    std::fs::create_dir_all(&d).unwrap();
    let sweep = d.join("tiny.toml");
    std::fs::write(&sweep, common::TINY_SWEEP).unwrap();
    let out = d.join("tiny");
    let (s, o) = (sweep.to_str().unwrap(), out.to_str().unwrap());
    let first = bin()
        .args(["run", s, "--out", o, "--log-every", "60"])
        .output()
        .unwrap();
    assert_eq!(first.status.code(), Some(0), "{}", stderr(&first));
    let report = out.join("report.html");
    let last = |o: &Output| stderr(o).lines().last().map(str::to_string);
    assert_eq!(
        last(&first),
        Some(format!("[softgrain] report: {}", report.display()))
    );
    for f in ["agg/tail_fits.parquet", "plots/curves_z.svg", "report.html"] {
        assert!(out.join(f).is_file(), "{f} missing: {}", stderr(&first));
    }
    // nothing new: nothing redone
    let before = std::fs::metadata(&report).unwrap().modified().unwrap();
    let again = bin().args(["run", s, "--out", o]).output().unwrap();
    assert_eq!(again.status.code(), Some(0));
    assert!(
        stderr(&again).contains("results up to date"),
        "{}",
        stderr(&again)
    );
    assert_eq!(last(&again), last(&first));
    assert_eq!(
        std::fs::metadata(&report).unwrap().modified().unwrap(),
        before
    );
    // a lost plot is made again
    std::fs::remove_file(out.join("plots/curves_z.svg")).unwrap();
    let third = bin().args(["results", o]).output().unwrap();
    assert_eq!(third.status.code(), Some(0), "{}", stderr(&third));
    assert!(!stderr(&third).contains("up to date"));
    assert!(out.join("plots/curves_z.svg").is_file());

    // aggregate --out: the same tables elsewhere, the dataset's agg/ untouched; a directory of
    // other files is refused
    let elsewhere = d.join("elsewhere").join("agg");
    let before_agg = std::fs::read(out.join("agg/tail_fits.parquet")).unwrap();
    let a = bin()
        .args([
            "aggregate",
            o,
            "--quiet",
            "--out",
            elsewhere.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(a.status.code(), Some(0), "{}", stderr(&a));
    for t in ["curves", "tail_fits", "force_hist", "bulk_modulus"] {
        let f = format!("{t}.parquet");
        assert_eq!(
            std::fs::read(elsewhere.join(&f)).unwrap(),
            std::fs::read(out.join("agg").join(&f)).unwrap(),
            "{f}"
        );
    }
    assert_eq!(
        std::fs::read(out.join("agg/tail_fits.parquet")).unwrap(),
        before_agg
    );
    let refused = bin()
        .args(["aggregate", o, "--quiet", "--out", d.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(refused.status.code(), Some(1));
    assert!(
        stderr(&refused).contains("holds other files"),
        "{}",
        stderr(&refused)
    );
    assert!(sweep.is_file(), "a refused --out keeps its files");

    // every command, its stdout closed before it starts: the same exit code, no panic
    let contacts = out.join("data/contacts");
    let cases: Vec<Vec<&str>> = vec![
        vec!["status", o],
        vec!["status", o, "--json"],
        vec!["schema", o],
        vec!["keys"],
        vec!["plan", s],
        vec!["plan", s, "--list"],
        vec!["aggregate", o, "--quiet"],
        vec!["plot", o],
        vec!["results", o],
        vec!["report", o],
        vec!["completions", "bash"],
        vec![
            "fit",
            contacts.to_str().unwrap(),
            "--column",
            "f",
            "--normalize",
            "--n-boot",
            "20",
            "--n-cluster-boot",
            "20",
        ],
        vec!["--help"],
        vec!["--version"],
        vec!["status", "/nonexistent-softgrain-dataset"],
    ];
    for args in &cases {
        let normal = bin().args(args).stdout(Stdio::null()).output().unwrap();
        let (code, err) = closed_pipe(args);
        assert_eq!(
            code,
            normal.status.code(),
            "{args:?}: exit code with a closed pipe; stderr: {err}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("Broken pipe"),
            "{args:?}: {err}"
        );
    }
    // damaged data gives status 12 through a closed pipe too
    let part = std::fs::read_dir(out.join("data/steps"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("part-")
        })
        .unwrap();
    let bytes = std::fs::read(&part).unwrap();
    std::fs::write(&part, &bytes[..bytes.len() / 2]).unwrap();
    assert_eq!(closed_pipe(&["status", o]).0, Some(12));
    let _ = std::fs::remove_dir_all(&d);
}

/// `softgrain ...` lines of README's `sh` blocks (continuations joined, comments and
/// redirections cut), as words.
fn readme_commands() -> Vec<(usize, Vec<String>)> {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let mut out = Vec::new();
    let mut in_sh = false;
    let mut pending: Option<(usize, String)> = None;
    for (i, line) in text.lines().enumerate() {
        if line.starts_with("```") {
            in_sh = line.trim() == "```sh";
            continue;
        }
        if !in_sh {
            continue;
        }
        let (n, mut l) = match pending.take() {
            Some((n, p)) => (n, format!("{p} {}", line.trim())),
            None => (i + 1, line.trim().to_string()),
        };
        if let Some(stripped) = l.strip_suffix('\\') {
            pending = Some((n, stripped.to_string()));
            continue;
        }
        if let Some(k) = l.find(" #") {
            l.truncate(k);
        }
        let words = shell_words(&l);
        if words.first().map(String::as_str) == Some("softgrain") {
            out.push((n, words));
        }
    }
    out
}

/// Whitespace-separated words, single and double quotes grouping, up to the first unquoted
/// pipe, redirection, `&` or `;`.
fn shell_words(s: &str) -> Vec<String> {
    let mut words = Vec::new();
    let mut cur = String::new();
    let mut quote: Option<char> = None;
    let mut any = false;
    for c in s.chars() {
        match (quote, c) {
            (Some(q), c) if c == q => quote = None,
            (Some(_), c) => cur.push(c),
            (None, '\'' | '"') => {
                quote = Some(c);
                any = true;
            }
            (None, '|' | '>' | '<' | '&' | ';') => break,
            (None, c) if c.is_whitespace() => {
                if any || !cur.is_empty() {
                    words.push(std::mem::take(&mut cur));
                    any = false;
                }
            }
            (None, c) => cur.push(c),
        }
    }
    if any || !cur.is_empty() {
        words.push(cur);
    }
    words
}

#[test]
fn every_readme_command_parses_and_names_files_that_exist() {
    use clap::Parser;
    let cmds = readme_commands();
    assert!(
        cmds.len() >= 15,
        "README has {} softgrain commands",
        cmds.len()
    );
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut subcommands = std::collections::BTreeSet::new();
    for (line, words) in &cmds {
        if let Err(e) = softgrain::cli::Cli::try_parse_from(words) {
            // --help and --version "fail" by printing
            use clap::error::ErrorKind::{DisplayHelp, DisplayVersion};
            assert!(
                matches!(e.kind(), DisplayHelp | DisplayVersion),
                "README.md:{line}: `{}` does not parse: {e}",
                words.join(" ")
            );
        }
        for w in &words[1..] {
            if w.starts_with("sweeps/") {
                assert!(root.join(w).is_file(), "README.md:{line}: no file {w}");
            }
        }
        subcommands.insert(words.get(1).cloned().unwrap_or_default());
    }
    for c in [
        "run",
        "results",
        "status",
        "plot",
        "fit",
        "slurm",
        "aggregate",
        "report",
    ] {
        assert!(subcommands.contains(c), "README shows no `softgrain {c}`");
    }
}
