//! Broken-scene detection: a point inside another membrane, a self-crossing membrane, or a
//! membrane turned inside out (MODEL.md section 3). Run after each relaxation and at each record
//! of a ramp; O(N log N + points near overlapping bounding boxes), never all pairs of membranes.

use crate::math::{Real, Vec2, point_in_polygon, polygon_area, segments_cross};
use crate::model::Packing;
use std::fmt;

/// What is broken, and where.
#[derive(Clone, Debug, PartialEq)]
pub enum Tangle {
    /// Point `point` of membrane `membrane` lies inside membrane `other`.
    PointInside {
        /// Owner of the point.
        membrane: usize,
        /// Index of the point within its membrane.
        point: usize,
        /// The membrane it is inside.
        other: usize,
    },
    /// Two springs of one membrane cross.
    SelfCrossing {
        /// The membrane.
        membrane: usize,
        /// First spring.
        s1: usize,
        /// Second spring.
        s2: usize,
    },
    /// Negative (clockwise) area.
    InsideOut {
        /// The membrane.
        membrane: usize,
    },
}

impl fmt::Display for Tangle {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Tangle::PointInside {
                membrane,
                point,
                other,
            } => {
                write!(
                    f,
                    "point {point} of membrane {membrane} is inside membrane {other}"
                )
            }
            Tangle::SelfCrossing { membrane, s1, s2 } => {
                write!(f, "springs {s1} and {s2} of membrane {membrane} cross")
            }
            Tangle::InsideOut { membrane } => write!(f, "membrane {membrane} is inside out"),
        }
    }
}

#[derive(Clone, Copy)]
struct Bbox {
    lo: Vec2,
    hi: Vec2,
}

fn bbox(pts: &[Vec2]) -> Bbox {
    let mut b = Bbox {
        lo: pts[0],
        hi: pts[0],
    };
    for p in pts {
        b.lo.x = b.lo.x.min(p.x);
        b.lo.y = b.lo.y.min(p.y);
        b.hi.x = b.hi.x.max(p.x);
        b.hi.y = b.hi.y.max(p.y);
    }
    b
}

fn inside(b: &Bbox, p: Vec2) -> bool {
    p.x >= b.lo.x && p.x <= b.hi.x && p.y >= b.lo.y && p.y <= b.hi.y
}

/// The first broken feature found, in a deterministic order, or `None`.
pub fn find_tangle(pack: &Packing) -> Option<Tangle> {
    let nm = pack.n_membranes;
    let n = pack.n_points;
    let boxes: Vec<Bbox> = (0..nm).map(|k| bbox(pack.membrane(k))).collect();
    for k in 0..nm {
        let ring = pack.membrane(k);
        if polygon_area(ring) <= 0.0 {
            return Some(Tangle::InsideOut { membrane: k });
        }
        if let Some((s1, s2)) = self_crossing(ring) {
            return Some(Tangle::SelfCrossing {
                membrane: k,
                s1,
                s2,
            });
        }
    }
    // Sweep and prune on x to find overlapping bounding boxes.
    let mut order: Vec<usize> = (0..nm).collect();
    order.sort_by(|&a, &b| boxes[a].lo.x.total_cmp(&boxes[b].lo.x).then(a.cmp(&b)));
    let mut found: Option<Tangle> = None;
    for (oi, &a) in order.iter().enumerate() {
        for &b in &order[oi + 1..] {
            if boxes[b].lo.x > boxes[a].hi.x {
                break;
            }
            if boxes[b].lo.y > boxes[a].hi.y || boxes[a].lo.y > boxes[b].hi.y {
                continue;
            }
            for (m, o) in [(a, b), (b, a)] {
                for (i, p) in pack.membrane(m).iter().enumerate() {
                    if inside(&boxes[o], *p) && point_in_polygon(*p, pack.membrane(o)) {
                        let t = Tangle::PointInside {
                            membrane: m,
                            point: i,
                            other: o,
                        };
                        // Keep the smallest (membrane, point) for a deterministic report.
                        let better = match &found {
                            Some(Tangle::PointInside {
                                membrane, point, ..
                            }) => (m, i) < (*membrane, *point),
                            _ => true,
                        };
                        if better {
                            found = Some(t);
                        }
                        break;
                    }
                }
            }
        }
    }
    let _ = n;
    found
}

/// First pair of crossing non-adjacent springs of a ring, or `None`.
fn self_crossing(ring: &[Vec2]) -> Option<(usize, usize)> {
    let n = ring.len();
    if n < 4 {
        return None;
    }
    // Segment bounding boxes for a cheap reject.
    let seg = |s: usize| (ring[s], ring[(s + 1) % n]);
    let sb: Vec<(Real, Real, Real, Real)> = (0..n)
        .map(|s| {
            let (p, q) = seg(s);
            (p.x.min(q.x), p.x.max(q.x), p.y.min(q.y), p.y.max(q.y))
        })
        .collect();
    for s1 in 0..n {
        for s2 in s1 + 2..n {
            if s1 == 0 && s2 == n - 1 {
                continue;
            }
            let (a, b) = (sb[s1], sb[s2]);
            if a.1 < b.0 || b.1 < a.0 || a.3 < b.2 || b.3 < a.2 {
                continue;
            }
            let (p, q) = seg(s1);
            let (r, t) = seg(s2);
            if segments_cross(p, q, r, t) {
                return Some((s1, s2));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ring(c: Vec2, r: Real, n: usize) -> Vec<Vec2> {
        (0..n)
            .map(|s| {
                let t = 2.0 * std::f64::consts::PI * s as Real / n as Real;
                c + Vec2::new(t.cos(), t.sin()) * r
            })
            .collect()
    }

    #[test]
    fn separate_rings_are_fine_overlapping_are_not() {
        let mut pos = ring(Vec2::new(2.0, 2.0), 1.0, 16);
        pos.extend(ring(Vec2::new(4.5, 2.0), 1.0, 16));
        assert_eq!(
            find_tangle(&Packing::from_positions(16, 10.0, pos.clone())),
            None
        );
        let mut pos = ring(Vec2::new(2.0, 2.0), 1.0, 16);
        pos.extend(ring(Vec2::new(3.5, 2.0), 1.0, 16));
        assert!(matches!(
            find_tangle(&Packing::from_positions(16, 10.0, pos)),
            Some(Tangle::PointInside { .. })
        ));
    }

    #[test]
    fn figure_eight_and_inside_out() {
        let mut pos = ring(Vec2::new(2.0, 2.0), 1.0, 8);
        pos.swap(1, 5);
        let t = find_tangle(&Packing::from_positions(8, 10.0, pos));
        assert!(
            matches!(
                t,
                Some(Tangle::SelfCrossing { .. }) | Some(Tangle::InsideOut { .. })
            ),
            "{t:?}"
        );
        let mut pos = ring(Vec2::new(2.0, 2.0), 1.0, 8);
        pos.reverse();
        assert_eq!(
            find_tangle(&Packing::from_positions(8, 10.0, pos)),
            Some(Tangle::InsideOut { membrane: 0 })
        );
    }
}
