//! Build script: tells the cross-ISA tests whether the build machine runs AVX2, so that on a CPU
//! without it they are reported as ignored (with the reason) instead of passing without
//! comparing anything. It sets `cfg(softgrain_host_avx2)` when the host is x86-64 with AVX2 and
//! the build is for the host itself.

fn main() {
    println!("cargo::rustc-check-cfg=cfg(softgrain_host_avx2)");
    println!("cargo::rerun-if-changed=src/build.rs");
    let native = std::env::var("HOST").ok() == std::env::var("TARGET").ok();
    if native && host_has_avx2() {
        println!("cargo::rustc-cfg=softgrain_host_avx2");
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
