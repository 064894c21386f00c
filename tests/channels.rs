//! The open-channel analysis on constructed geometries with known answers: a straight channel
//! open or closed by its width against the probe, a lattice of blocks with one wide gap, and a
//! sweep that does not ask for the analysis running none.

use softgrain::channels::analyse;
use softgrain::{Packing, Real, Vec2};

/// A rectangle `[x0, x1] x [y0, y1]` as a counter-clockwise ring of `4 m` points.
fn rect(x0: Real, y0: Real, x1: Real, y1: Real, m: usize) -> Vec<Vec2> {
    let mut v = Vec::new();
    let t = |k: usize| k as Real / m as Real;
    for k in 0..m {
        v.push(Vec2::new(x0 + (x1 - x0) * t(k), y0));
    }
    for k in 0..m {
        v.push(Vec2::new(x1, y0 + (y1 - y0) * t(k)));
    }
    for k in 0..m {
        v.push(Vec2::new(x1 - (x1 - x0) * t(k), y1));
    }
    for k in 0..m {
        v.push(Vec2::new(x0, y1 - (y1 - y0) * t(k)));
    }
    v
}

/// Two blocks that fill the box but for a horizontal channel of width `c` from wall to wall:
/// a probe passes exactly when `c >= d_c + w` (clear of both blocks' thickened surfaces).
#[test]
fn a_straight_channel_is_open_exactly_when_the_probe_fits() {
    let (l, dc, w) = (4.0, 0.1, 0.06);
    let need = dc + w;
    for (c, open) in [
        (need * 1.15, true),
        (need * 0.85, false),
        (0.5, true),
        (0.01, false),
    ] {
        let y0 = 0.5 * (l - c);
        let mut pos = rect(0.0, 0.0, l, y0, 40);
        pos.extend(rect(0.0, y0 + c, l, l, 40));
        let pack = Packing::from_positions(160, l, pos);
        let ch = analyse(&pack, dc, w, &[]);
        assert!(ch.cell <= 0.25 * 0.5 * need + 1e-12);
        assert_eq!(ch.spans_x, open, "channel {c}: {ch:?}");
        assert!(!ch.spans_y, "channel {c}");
        if open {
            assert_eq!(ch.components.len(), 1, "channel {c}");
            // the open band is c - (d_c + w) wide, to a cell
            let want = (c - need) * l / (l * l);
            assert!(
                (ch.open_fraction - want).abs() <= 2.0 * ch.cell / l,
                "{c}: {} {want}",
                ch.open_fraction
            );
            assert_eq!(ch.spanning_fraction, ch.open_fraction);
            assert_eq!(ch.components[0].spans(), "x");
        } else {
            assert_eq!(ch.open_fraction, 0.0, "channel {c}");
            assert!(ch.components.is_empty());
        }
    }
}

/// A 3 x 3 lattice of blocks with narrow gaps (closed to the probe) but one wide vertical gap:
/// the only open path joins the bottom and top walls.
#[test]
fn a_lattice_with_one_wide_gap_spans_only_along_it() {
    let (l, dc, w) = (6.0, 0.1, 0.05);
    let narrow = 0.5 * (dc + w);
    let wide = 3.0 * (dc + w);
    // column edges: blocks 0 | narrow | 1 | wide | 2
    let side = (l - narrow - wide) / 3.0;
    let xs = [
        (0.0, side),
        (side + narrow, 2.0 * side + narrow),
        (2.0 * side + narrow + wide, l),
    ];
    let hs = (l - 2.0 * narrow) / 3.0;
    let ys = [
        (0.0, hs),
        (hs + narrow, 2.0 * hs + narrow),
        (2.0 * hs + 2.0 * narrow, l),
    ];
    let mut pos = Vec::new();
    for &(x0, x1) in &xs {
        for &(y0, y1) in &ys {
            pos.extend(rect(x0, y0, x1, y1, 24));
        }
    }
    let pack = Packing::from_positions(96, l, pos);
    let ch = analyse(&pack, dc, w, &[]);
    assert!(ch.spans_y && !ch.spans_x, "{ch:?}");
    assert_eq!(ch.components.len(), 1);
    let want = (wide - (dc + w)) * l / (l * l);
    assert!(
        (ch.open_fraction - want).abs() <= 2.0 * ch.cell / l,
        "{} {want}",
        ch.open_fraction
    );
    // a probe wider than the wide gap finds nothing
    let ch = analyse(&pack, dc, wide, &[]);
    assert!(ch.components.is_empty() && !ch.spans_y);
}

/// The analysis runs once per record where `record.channels` asks for it and never otherwise;
/// its columns are null when it did not run.
#[test]
fn the_analysis_runs_only_when_asked() {
    use softgrain::channels::analyses_on_this_thread;
    use softgrain::io::tables::steps_table;
    let plan = softgrain::sweep::Plan::from_str(
        r#"
name = "ch"
seed = 2
[scene]
n_membranes = 6
n_points = 24
box = 8.0
[protocol]
p_l0 = [0, 10, 20]
"#,
        std::path::Path::new("ch.toml"),
    )
    .unwrap();
    let job = &plan.replicas[0];
    let mut record = softgrain::params::RecordParams::default();
    let before = analyses_on_this_thread();
    let off = softgrain::runner::simulate(job, "ch", &record);
    assert_eq!(analyses_on_this_thread(), before);
    assert!(steps_table(&off).pore_probe.iter().all(|p| p.is_none()));
    record.channels = true;
    let on = softgrain::runner::simulate(job, "ch", &record);
    assert_eq!(analyses_on_this_thread(), before + on.records.len() as u64);
    let st = steps_table(&on);
    assert!(st.pore_probe.iter().all(|p| *p == Some(0.05)));
    // dilute at P*l0 = 0: the pore space spans both ways
    assert_eq!(st.pore_spans[0].as_ref().map(|c| c.0.as_str()), Some("xy"));
    // open contacts: at P*l0 = 0 there are none to count; later a fraction in [0, 1)
    assert_eq!(st.open_contact_fraction[0], None);
    for (n, f) in st.n_contacts.iter().zip(&st.open_contact_fraction) {
        assert_eq!(f.is_some(), *n > 0);
        assert!(f.is_none_or(|f| (0.0..1.0).contains(&f)));
    }
    // the analysis changes no other column
    let (a, b) = (steps_table(&off), steps_table(&on));
    assert_eq!(a.f_wall, b.f_wall);
    assert_eq!(a.porosity, b.porosity);
}

/// The force-based view's fraction: contacts below the threshold times the mean force.
#[test]
fn open_contacts_are_those_below_the_threshold() {
    use softgrain::channels::open_contact_fraction;
    assert_eq!(open_contact_fraction(&[], 0.1), None);
    // mean 5/6: below 1/12 are 0.0 and 0.05, below 5/6 also 0.1
    let f = [0.0, 0.05, 0.1, 1.0, 1.85, 2.0];
    assert_eq!(open_contact_fraction(&f, 0.1), Some(2.0 / 6.0));
    assert_eq!(open_contact_fraction(&f, 1.0), Some(3.0 / 6.0));
}

/// The joint view on a wall of membranes across the box: a column of two blocks in contact
/// (their gap narrower than d_c) and a third block in contact with the upper one stands
/// between the left and right pore spaces. Geometrically nothing spans x. With both contacts
/// closed (carrying force) the joint view is the geometric one; with the contact of blocks 0
/// and 1 open the probe passes through its gap and the joint view spans x; with only the
/// contact of 1 and 2 open (a gap that leads nowhere new) it does not. The closed list never
/// changes the geometric view.
#[test]
fn an_open_contact_lets_the_joint_view_through_its_gap() {
    let (l, dc, w) = (4.0, 0.1, 0.05);
    let gap = 0.5 * dc;
    let y = 1.6;
    // block 0 from below the floor up to y, block 1 from y + gap up past the ceiling; block 2
    // to the right of block 1's upper part, in contact with it
    let mut pos = rect(1.5, -0.5, 2.5, y, 30);
    pos.extend(rect(1.5, y + gap, 2.5, l + 0.5, 30));
    pos.extend(rect(2.5 + gap, 3.0, 3.5, l + 0.5, 30));
    let pack = Packing::from_positions(120, l, pos);
    let geometric = analyse(&pack, dc, w, &[(0, 1), (1, 2)]);
    assert!(!geometric.spans_x && geometric.spans_y, "{geometric:?}");
    assert_eq!(geometric.joint_spans(), geometric.spans());
    assert_eq!(
        geometric.joint_spanning_fraction,
        geometric.spanning_fraction
    );
    // (pairs in either order)
    let open01 = analyse(&pack, dc, w, &[(2, 1)]);
    assert!(open01.joint_spans_x, "{open01:?}");
    assert_eq!(open01.joint_spans(), "xy");
    // the gap itself is thin: the joint spanning area exceeds the pores' by little
    assert!(open01.joint_spanning_fraction > open01.spanning_fraction);
    assert!(open01.joint_spanning_fraction < open01.open_fraction + 0.02);
    let open12 = analyse(&pack, dc, w, &[(0, 1)]);
    assert!(!open12.joint_spans_x, "{open12:?}");
    let all_open = analyse(&pack, dc, w, &[]);
    assert_eq!(all_open.joint_spans(), "xy");
    for ch in [&open01, &open12, &all_open] {
        assert_eq!(ch.components, geometric.components);
        assert_eq!(ch.spans(), geometric.spans());
    }
    // a closed pair that is not a neighbour, or out of range, changes nothing
    let far = analyse(&pack, dc, w, &[(0, 1), (1, 2), (0, 2), (7, 9)]);
    assert_eq!(far, geometric);
}

/// A near miss (a gap wider than d_c, so no contact and no force, but narrower than d_c + w)
/// blocks the probe geometrically and is passable in the joint view.
#[test]
fn a_near_miss_is_passable_in_the_joint_view() {
    let (l, dc, w) = (4.0, 0.1, 0.05);
    let gap = dc + 0.5 * w;
    let mut pos = rect(1.5, -0.5, 2.5, 1.6, 30);
    pos.extend(rect(1.5, 1.6 + gap, 2.5, l + 0.5, 30));
    let pack = Packing::from_positions(60, l, pos);
    let ch = analyse(&pack, dc, w, &[]);
    assert!(!ch.spans_x && ch.joint_spans_x, "{ch:?}");
    // wider than the probe needs: open in both views
    let mut pos = rect(1.5, -0.5, 2.5, 1.6, 30);
    pos.extend(rect(1.5, 1.6 + 1.3 * (dc + w), 2.5, l + 0.5, 30));
    let ch = analyse(&Packing::from_positions(60, l, pos), dc, w, &[(0, 1)]);
    assert!(ch.spans_x && ch.joint_spans_x, "{ch:?}");
}

/// The closed contacts are those at or above the threshold.
#[test]
fn closed_pairs_are_the_contacts_at_or_above_the_threshold() {
    use softgrain::channels::closed_pairs;
    assert!(closed_pairs(&[], 0.1).is_empty());
    // mean 5/6: at or above 1/12 are the last four
    let c = [
        (0, 1, 0.0),
        (0, 2, 0.05),
        (1, 2, 0.1),
        (1, 3, 1.0),
        (2, 3, 1.85),
        (3, 4, 2.0),
    ];
    assert_eq!(closed_pairs(&c, 0.1), vec![(1, 2), (1, 3), (2, 3), (3, 4)]);
}

/// On a relaxed packing whose pore space is closed, the joint view with every contact open
/// spans both ways (each gap is passable, so the space between the membranes is one), and it
/// grows as contacts open.
#[test]
fn a_packing_with_every_contact_open_is_passable_in_the_joint_view() {
    use softgrain::protocol::{ProtocolParams, run_replica};
    let scene = softgrain::SceneParams {
        n_membranes: 16,
        n_points: 32,
        box_size: 10.5,
        eps_l0: 300.0,
        seed: 3,
        ..Default::default()
    };
    let proto = ProtocolParams {
        schedule: vec![0.0, 10.0, 20.0, 30.0].into(),
        ..Default::default()
    };
    let mut last = None;
    run_replica(&scene, &proto, &Default::default(), |r, p| {
        last = Some((r.obs.contacts.clone(), p.clone()))
    })
    .unwrap();
    let (contacts, pack) = last.unwrap();
    assert!(
        contacts.len() > 16,
        "a jammed packing: {} contacts",
        contacts.len()
    );
    let (dc, w) = (scene.dc(), 0.05 * scene.r0);
    let all: Vec<(u32, u32)> = contacts.iter().map(|c| (c.i, c.j)).collect();
    let closed = analyse(&pack, dc, w, &all);
    assert_eq!(closed.spans(), "none", "{closed:?}");
    let every = analyse(&pack, dc, w, &[]);
    assert_eq!(every.joint_spans(), "xy", "{every:?}");
    assert!(every.joint_spanning_fraction > closed.open_fraction);
    let half = analyse(&pack, dc, w, &all[..all.len() / 2]);
    assert!(closed.joint_spanning_fraction <= half.joint_spanning_fraction);
    assert!(half.joint_spanning_fraction <= every.joint_spanning_fraction);
}

/// A known answer: isolated convex regular polygons, away from the walls and from each other.
/// The closed region of each is the polygon grown by R (its Minkowski sum with a disc), of
/// area A + P R + pi R^2, so the open fraction is exact. The exact-distance classification
/// gets it to a small fraction of a cell along the boundary at the default spacing, and closer
/// on finer grids.
#[test]
fn the_open_area_of_isolated_polygons_is_exact() {
    use softgrain::channels::analyse_on_grid;
    let (l, dc, w) = (6.0, 0.2, 0.05);
    let r = 0.5 * (dc + w);
    let centres = [
        (1.5, 1.5, 0.9, 0.1),
        (4.3, 1.7, 1.1, 0.4),
        (2.9, 4.4, 1.0, 1.3),
    ];
    let n = 16;
    let mut pos = Vec::new();
    let mut closed_area = 0.0;
    for &(x, y, rho, phase) in &centres {
        let step = std::f64::consts::TAU / n as Real;
        for k in 0..n {
            let t = phase + step * k as Real;
            pos.push(Vec2::new(x + rho * t.cos(), y + rho * t.sin()));
        }
        let side = 2.0 * rho * (0.5 * step).sin();
        let area = 0.5 * n as Real * rho * rho * step.sin();
        closed_area += area + n as Real * side * r + std::f64::consts::PI * r * r;
    }
    let want = 1.0 - closed_area / (l * l);
    let pack = Packing::from_positions(n, l, pos);
    let default = analyse(&pack, dc, w, &[]);
    let rel = |f: Real| (f - want).abs() / want;
    assert!(
        rel(default.open_fraction) < 1e-3,
        "{} against {want}",
        default.open_fraction
    );
    for k in [8.0, 16.0] {
        let fine = analyse_on_grid(&pack, dc, w, &[], r / k);
        assert!(
            rel(fine.open_fraction) < 3e-4,
            "R/{k}: {} against {want}",
            fine.open_fraction
        );
    }
    assert_eq!(default.components.len(), 1);
    assert_eq!(default.spans(), "xy");
}

/// Grid refinement on real packings: a frictional and a frictionless inflation through dense
/// pressures (the scene of `sweeps/open-channels.toml` at N = 16), where the pore space is thin
/// slivers between membranes. At every record the open fraction at the default spacing (R / 6)
/// agrees with that at R / 16 to 1% (or to one cell of area where the pores
/// have all but closed).
#[test]
fn the_open_fraction_converges_under_grid_refinement() {
    use softgrain::channels::analyse_on_grid;
    use softgrain::protocol::{ProtocolParams, run_replica};
    for friction in [softgrain::Friction::High, softgrain::Friction::Zero] {
        let scene = softgrain::SceneParams {
            n_membranes: 16,
            n_points: 32,
            box_size: 9.3,
            eps_l0: 300.0,
            friction,
            seed: 4,
            ..softgrain::SceneParams::default()
        };
        let protocol = ProtocolParams {
            schedule: vec![0.0, 8.0, 24.0, 40.0, 56.0].into(),
            ..ProtocolParams::default()
        };
        let (dc, w) = (scene.dc(), 0.05 * scene.r0);
        let r = 0.5 * (dc + w);
        let mut seen = 0;
        run_replica(&scene, &protocol, &Default::default(), |rec, pack| {
            let coarse = analyse(pack, dc, w, &[]);
            let fine = analyse_on_grid(pack, dc, w, &[], r / 16.0);
            let (lx, ly) = pack.sides();
            let cell = coarse.cell * coarse.cell / (lx * ly);
            let err = (coarse.open_fraction - fine.open_fraction).abs();
            assert!(
                err <= 0.01 * fine.open_fraction || err <= cell,
                "{friction:?} P*l0 = {}: {} by default against {} at R/16",
                rec.p_l0,
                coarse.open_fraction,
                fine.open_fraction
            );
            seen += 1;
        })
        .unwrap();
        assert_eq!(seen, 5);
    }
}
