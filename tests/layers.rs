//! The layering that `src/lib.rs` states is the one the code has: every `crate::` path in a
//! module's source (outside its tests and comments) names a module of a lower layer, so the
//! modules form no import circle. The layer list is read from lib.rs between its `layers`
//! markers, and every top-level module is in it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// The modules of lib.rs's layer list, lowest first.
fn layers(root: &Path) -> Vec<String> {
    let lib = std::fs::read_to_string(root.join("src/lib.rs")).unwrap();
    let a = lib
        .find("<!-- layers -->")
        .expect("lib.rs: no <!-- layers --> marker");
    let b = lib
        .find("<!-- /layers -->")
        .expect("lib.rs: no <!-- /layers --> marker");
    lib[a..b]
        .lines()
        .filter_map(|l| l.trim_start_matches("//!").trim().strip_prefix("1. [`"))
        .filter_map(|l| l.split('`').next())
        .map(str::to_string)
        .collect()
}

/// A source file without its `#[cfg(test)]` tail and without comments.
fn code(text: &str) -> String {
    let text = text.split("#[cfg(test)]").next().unwrap_or("");
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `.rs` file below `dir`.
fn rust_files(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The top-level modules each top-level module uses (`crate::name` paths).
fn uses(root: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let src = root.join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(&src).unwrap();
        let first = rel
            .components()
            .next()
            .unwrap()
            .as_os_str()
            .to_string_lossy();
        let module = first.trim_end_matches(".rs").to_string();
        if ["lib", "main", "build", "doc"].contains(&module.as_str()) {
            continue;
        }
        let text = code(&std::fs::read_to_string(&f).unwrap());
        let set = out.entry(module.clone()).or_default();
        for part in text.split("crate::").skip(1) {
            let name: String = part
                .chars()
                .take_while(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '_')
                .collect();
            if !name.is_empty() && name != module {
                set.insert(name);
            }
        }
    }
    out
}

#[test]
fn every_module_uses_only_lower_layers() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let order = layers(root);
    assert!(order.len() >= 10, "lib.rs lists {order:?}");
    let rank: BTreeMap<&str, usize> = order
        .iter()
        .enumerate()
        .map(|(i, m)| (m.as_str(), i))
        .collect();
    let uses = uses(root);
    let mut wrong = Vec::new();
    for (module, deps) in &uses {
        let Some(&r) = rank.get(module.as_str()) else {
            wrong.push(format!("{module} is not in lib.rs's layer list"));
            continue;
        };
        for d in deps {
            match rank.get(d.as_str()) {
                // a re-export at the crate root (crate::Real, crate::PHYSICS_VERSION) is not a module
                None if !uses.contains_key(d) => {}
                None => wrong.push(format!("{module} uses {d}, which is not in the list")),
                Some(&rd) if rd >= r => {
                    wrong.push(format!("{module} (layer {r}) uses {d} (layer {rd})"))
                }
                Some(_) => {}
            }
        }
    }
    assert!(wrong.is_empty(), "layering broken:\n{}", wrong.join("\n"));
    // the list names real modules only
    for m in &order {
        assert!(
            uses.contains_key(m),
            "lib.rs lists {m}, which is not a module"
        );
    }
}
