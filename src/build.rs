//! Build script, with two jobs and no downloads:
//!
//! * the build's provenance: `SOFTGRAIN_GIT_COMMIT` is the commit of the source tree (with
//!   `-dirty` when tracked files differ from it), or says the binary was built outside a git
//!   checkout; datasets and `softgrain --version` carry it;
//! * `cfg(softgrain_host_avx2)` when the build machine is x86-64 with AVX2 and builds for
//!   itself, so that on a CPU without AVX2 the cross-ISA tests are reported as ignored (with
//!   the reason) instead of passing without comparing anything.

use std::process::Command;

fn main() {
    println!("cargo::rustc-check-cfg=cfg(softgrain_host_avx2)");
    println!("cargo::rerun-if-changed=src/build.rs");
    let native = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
    if native && host_has_avx2() {
        println!("cargo::rustc-cfg=softgrain_host_avx2");
    }
    println!("cargo::rustc-env=SOFTGRAIN_GIT_COMMIT={}", git_commit());
}

fn git(args: &[&str]) -> Option<String> {
    let dir = std::env::var("CARGO_MANIFEST_DIR").ok()?;
    let out = Command::new("git")
        .arg("-C")
        .arg(dir)
        .args(args)
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn git_commit() -> String {
    let Some(commit) = git(&["rev-parse", "HEAD"]).filter(|c| !c.is_empty()) else {
        return "unknown (built outside a git checkout)".into();
    };
    // rebuild when the checkout moves or its files change
    if let Some(d) = git(&["rev-parse", "--git-dir"]) {
        let d = std::path::Path::new(&d);
        let d = if d.is_absolute() {
            d.to_path_buf()
        } else {
            std::path::Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default()).join(d)
        };
        for f in ["HEAD", "index"] {
            println!("cargo::rerun-if-changed={}", d.join(f).display());
        }
    }
    for p in ["src", "Cargo.toml", "Cargo.lock"] {
        println!("cargo::rerun-if-changed={p}");
    }
    let dirty =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    if dirty {
        format!("{commit}-dirty")
    } else {
        commit
    }
}

#[cfg(target_arch = "x86_64")]
fn host_has_avx2() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

#[cfg(not(target_arch = "x86_64"))]
fn host_has_avx2() -> bool {
    false
}
