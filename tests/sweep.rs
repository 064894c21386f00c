//! Sweep files: grid expansion (product, zip groups, seeds) and the exact error of every bad
//! fixture (`tests/data/sweeps/bad/*.toml`, expected message on the first line after `# expect:`).

use softgrain::sweep::Plan;
use std::path::Path;

fn fixture(name: &str) -> Plan {
    Plan::from_file(&Path::new("tests/data/sweeps/good").join(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn every_bad_fixture_gives_its_message() {
    let mut n = 0;
    for e in std::fs::read_dir("tests/data/sweeps/bad").unwrap() {
        let p = e.unwrap().path();
        let text = std::fs::read_to_string(&p).unwrap();
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{}: no '# expect:' line", p.display()));
        let err = Plan::from_file(&p)
            .expect_err(&format!("{} must be rejected", p.display()))
            .to_string();
        assert!(
            err.starts_with(&p.display().to_string()),
            "{}: error must name the file: {err}",
            p.display()
        );
        assert!(
            err.contains(expect),
            "{}:\n  expected: {expect}\n  got:      {err}",
            p.display()
        );
        n += 1;
    }
    assert!(n >= 12, "fixtures missing: {n}");
}

#[test]
fn product_expands_last_axis_fastest_then_seeds() {
    let p = fixture("product.toml");
    assert_eq!(p.n_points, 6);
    assert_eq!(p.replicas.len(), 12);
    // axes sorted by key: eps_l0 (3) then friction (2), friction fastest, seeds innermost
    let keys: Vec<(f64, String, u32)> = p
        .replicas
        .iter()
        .map(|j| (j.scene.eps_l0, j.scene.friction.to_string(), j.seed_index))
        .collect();
    assert_eq!(keys[0], (100.0, "high".into(), 0));
    assert_eq!(keys[1], (100.0, "high".into(), 1));
    assert_eq!(keys[2], (100.0, "zero".into(), 0));
    assert_eq!(keys[11], (1000.0, "zero".into(), 1));
    let mut ids: Vec<&str> = p.replicas.iter().map(|j| j.id.as_str()).collect();
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 12, "ids are unique");
    assert!(p.replicas.iter().enumerate().all(|(i, j)| j.index == i));
}

#[test]
fn zip_groups_vary_together_and_explicit_seeds_are_used() {
    let p = fixture("zip.toml");
    assert_eq!(p.n_points, 6);
    assert_eq!(p.replicas.len(), 12);
    for j in &p.replicas {
        let expect_box = match j.scene.n_membranes {
            4 => 5.0,
            9 => 7.5,
            16 => 10.0,
            n => panic!("unexpected N {n}"),
        };
        assert_eq!(j.scene.box_size.to_bits(), f64::to_bits(expect_box));
        assert_eq!(j.scene.seed, [11, 12][j.seed_index as usize]);
        assert_eq!(j.snapshots, j.seed_index == 0);
    }
}

#[test]
fn adding_axis_values_keeps_existing_seeds_and_ids() {
    let base = "name = \"s\"\nseed = 5\nseeds = 3\n[scene]\nn_membranes = 4\nn_points = 12\n[protocol]\np_l0 = [0.0, 5.0]\n[axes]\neps_l0 = [100.0, 300.0]\n";
    let more = base.replace("[100.0, 300.0]", "[100.0, 200.0, 300.0]");
    let a = Plan::from_str(base, Path::new("a.toml")).unwrap();
    let b = Plan::from_str(&more, Path::new("b.toml")).unwrap();
    for j in &a.replicas {
        let k = b
            .replicas
            .iter()
            .find(|k| {
                k.scene.eps_l0.to_bits() == j.scene.eps_l0.to_bits() && k.seed_index == j.seed_index
            })
            .unwrap();
        assert_eq!((j.scene.seed, &j.id), (k.scene.seed, &k.id));
    }
    // and another master seed changes them
    let c = Plan::from_str(&base.replace("seed = 5", "seed = 6"), Path::new("c.toml")).unwrap();
    assert_ne!(a.replicas[0].scene.seed, c.replicas[0].scene.seed);
}

#[test]
fn the_demo_sweep_is_valid_and_mixes_friction_and_stiffness() {
    let p = Plan::demo();
    assert_eq!(p.name, "demo");
    assert!(
        p.replicas
            .iter()
            .any(|j| j.scene.friction == softgrain::Friction::High && j.snapshots)
    );
    assert!(
        p.replicas
            .iter()
            .any(|j| j.scene.friction == softgrain::Friction::Zero && j.snapshots)
    );
    let mut e: Vec<u64> = p
        .replicas
        .iter()
        .map(|j| j.scene.eps_l0.to_bits())
        .collect();
    e.sort();
    e.dedup();
    assert_eq!(e.len(), 2);
    assert!(p.warnings.is_empty(), "{:?}", p.warnings);
}

/// Replica ids and derived seeds are part of every dataset on disk: a change to the canonical
/// form of the parameters (field names, order, choice names) or to PHYSICS_VERSION shows up here.
#[test]
fn the_demo_plan_keeps_its_replica_ids_and_seeds() {
    let p = Plan::demo();
    assert_eq!(p.hash, "a3596e4b7ff84a19");
    let first: Vec<(&str, u64)> = p.replicas[..5]
        .iter()
        .map(|j| (j.id.as_str(), j.scene.seed))
        .collect();
    assert_eq!(
        first,
        [
            ("ed9de943eddb8ae4", 4369461050501817843),
            ("672091605446438a", 8460862061460800408),
            ("c806e1163078ff83", 2958517489134331374),
            ("963200727f8ba3f9", 2103713488765485223),
            ("a4c482f61d035dff", 3896459637280043331),
        ]
    );
}

/// Every sweep file users are pointed to plans as it is, without warnings (and the scene files
/// among them parse).
#[test]
fn every_shipped_sweep_plans() {
    let mut n = 0;
    for e in std::fs::read_dir("sweeps").unwrap() {
        let path = e.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        if !text.lines().any(|l| l.starts_with("name")) {
            softgrain::Scenario::from_file(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            continue;
        }
        if path.extension().is_some_and(|x| x == "toml") {
            let p = Plan::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(!p.replicas.is_empty(), "{}", path.display());
            assert!(
                p.warnings.is_empty(),
                "{}: {:?}",
                path.display(),
                p.warnings
            );
            n += 1;
        }
    }
    assert!(n >= 6, "{n} sweeps");
    // the frustration sweep's common seeds: every grid point starts from the same placements
    let p = Plan::from_file(Path::new("sweeps/frustration.toml")).unwrap();
    let seeds = |pt: &softgrain::sweep::ReplicaJob| pt.scene.seed;
    let first: Vec<u64> = p.replicas[..6].iter().map(seeds).collect();
    assert_eq!(first, [1, 2, 3, 4, 5, 6]);
    assert!(
        p.replicas
            .chunks(6)
            .all(|c| c.iter().map(seeds).eq(first.iter().copied()))
    );
}
