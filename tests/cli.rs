//! The `softgrain scene` command: records as JSON lines with the documented keys, bad input
//! rejected with the key and position, and a failing scene exits non-zero after printing the
//! records it finished.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_softgrain"))
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("softgrain-cli-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const KEYS: &[&str] = &[
    "p_l0",
    "f_wall",
    "f_wall_left",
    "f_wall_right",
    "f_wall_bottom",
    "f_wall_top",
    "porosity",
    "z",
    "f_contact_mean",
    "residual",
    "relax_steps",
    "stop",
    "f_inflation_net_x",
    "f_inflation_net_y",
];

#[test]
fn scene_jsonl_has_documented_keys() {
    let d = tmpdir("ok");
    let f = write(
        &d,
        "s.toml",
        "[scene]\nn_membranes = 4\nn_points = 16\nbox = 5.0\neps_l0 = 300.0\n[protocol]\np_l0 = { start = 0, stop = 30, step = 10 }\n",
    );
    let out = bin()
        .args(["scene", f.to_str().unwrap(), "--format", "jsonl"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 4);
    for (k, l) in lines.iter().enumerate() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        for key in KEYS {
            let x = &v[*key];
            assert!(x.is_number() || x.is_string(), "line {k}: key {key} is {x}");
        }
        assert_eq!(v["p_l0"].as_f64().unwrap(), 10.0 * k as f64);
        assert_eq!(v["stop"], "converged");
        // one schema: the record's keys are the steps table's own columns (less
        // replica_failed, which is not known while the replica runs)
        use softgrain::io::schema::{Steps, Table};
        let mut want: Vec<&str> = Steps::columns()
            .iter()
            .map(|c| c.name)
            .filter(|n| *n != "replica_failed")
            .collect();
        let mut got: Vec<&str> = v.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        want.sort_unstable();
        got.sort_unstable();
        assert_eq!(got, want, "line {k}");
    }
}

/// docs/keys.md and docs/data-dictionary.md are what `softgrain keys` and `softgrain schema`
/// print: the registry and the schema are their one source.
#[test]
fn readme_key_table_and_data_dictionary_are_generated() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let between = |file: &str, tag: &str| -> String {
        let text = std::fs::read_to_string(root.join(file)).unwrap();
        let (open, close) = (format!("<!-- {tag} -->\n"), format!("<!-- /{tag} -->"));
        let a = text
            .find(&open)
            .unwrap_or_else(|| panic!("{file}: no {open}"))
            + open.len();
        let b = text[a..]
            .find(&close)
            .unwrap_or_else(|| panic!("{file}: no {close}"))
            + a;
        text[a..b].to_string()
    };
    let run = |cmd: &str| {
        let out = bin().arg(cmd).output().unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap()
    };
    assert_eq!(
        between("docs/keys.md", "keys"),
        run("keys"),
        "docs/keys.md is stale: paste `softgrain keys` between the markers"
    );
    assert_eq!(
        between("docs/data-dictionary.md", "schema"),
        run("schema"),
        "docs/data-dictionary.md is stale: paste `softgrain schema` between the markers"
    );
}

#[test]
fn bad_scene_names_key_and_line() {
    let d = tmpdir("bad");
    let f = write(
        &d,
        "s.toml",
        "[scene]\nn_membranes = 4\ncontact_range = -1.0\n",
    );
    let out = bin().args(["scene", f.to_str().unwrap()]).output().unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(
            "s.toml:3:17: 'scene.contact_range': must be a finite number in (0e0, 1e2], got -1"
        ),
        "{err}"
    );
    assert!(out.stdout.is_empty() || String::from_utf8_lossy(&out.stdout).lines().count() <= 1);
}

#[test]
fn failing_scene_prints_finished_records_then_exits_nonzero() {
    let d = tmpdir("burst");
    // law area with n = 16, E = 1000: burst at P*l0 = 2 E tan(pi/16) = 397.8
    let f = write(
        &d,
        "s.toml",
        "[scene]\nn_membranes = 1\nn_points = 16\nbox = 400.0\npressure_law = \"area\"\n[protocol]\np_l0 = [0.0, 100.0, 500.0]\n",
    );
    let out = bin()
        .args(["scene", f.to_str().unwrap(), "--format", "jsonl"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 2, "{text}");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("failed at P*l0 = 500: burst"), "{err}");
    assert!(err.contains("warning: law 'area' bursts"), "{err}");
}
