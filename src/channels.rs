//! Open channels through the pore space (MODEL.md section 6): whether a solute of diameter `w`
//! can pass between the membranes from one wall to the opposite one.
//!
//! The pore space is the box minus the membranes, each membrane thickened by half the contact
//! range `d_c` (two membranes in contact keep their polygons up to `d_c` apart, so the gap of a
//! contact is not pore space). A probe of diameter `w` can stand where its centre lies outside
//! every membrane polygon and at least `R = (d_c + w) / 2` from every membrane segment. On a
//! grid that tiles the box with spacings at most `h = R / 6` every cell centre is classified exactly: inside a
//! polygon by scanlines (even-odd rule), near a segment by its exact point-to-segment distance
//! (each segment visits only the cells of its bounding box widened by `R`). A cell is open when
//! its centre is; the open area is the open cells' area (the midpoint rule, unbiased: the error
//! is a fraction of a cell along the open region's boundary, with either sign), and the open
//! cells' 4-connected components are labelled. A component spans x when it touches both walls
//! x = 0 and x = L_x (y likewise). Cost O(cells + points (l0 + 2R) R / h^2) per record; the
//! analysis runs only for records of sweeps that ask for it (`record.channels`).

use crate::math::{Real, Vec2};
use crate::model::Packing;
use std::cell::Cell;

/// Grid cells per probe radius R of the default analysis: at R / 6 the open fraction agrees
/// with a grid-converged one to about 0.5% on dense packings (`cargo bench --bench pores`).
pub const DEFAULT_CELLS_PER_R: f64 = 6.0;

/// Largest number of grid cells of one analysis (the spacing grows beyond it).
pub const MAX_CELLS: usize = 1 << 22;

/// One open component of the pore space.
#[derive(Clone, Debug, PartialEq)]
pub struct Component {
    /// Area of its open cells (where a probe's centre can be).
    pub area: Real,
    /// Touches the walls x = 0, x = L_x, y = 0, y = L_y.
    pub walls: [bool; 4],
}

impl Component {
    /// Touches both x walls.
    pub fn spans_x(&self) -> bool {
        self.walls[0] && self.walls[1]
    }
    /// Touches both y walls.
    pub fn spans_y(&self) -> bool {
        self.walls[2] && self.walls[3]
    }
    /// `none`, `x`, `y` or `xy`.
    pub fn spans(&self) -> &'static str {
        spans_name(self.spans_x(), self.spans_y())
    }
}

/// The open channels of one state.
#[derive(Clone, Debug, PartialEq)]
pub struct Channels {
    /// Probe diameter w.
    pub probe: Real,
    /// Fraction of the contacts that count as open (see [`open_contact_fraction`]; `None`
    /// without contacts or before it is set).
    pub open_contacts: Option<Real>,
    /// Grid spacing used (the larger of the two sides of a cell).
    pub cell: Real,
    /// Open area (where a probe's centre can be) over the box area.
    pub open_fraction: Real,
    /// Open area of the components that span x or y, over the box area.
    pub spanning_fraction: Real,
    /// Some component touches both x walls.
    pub spans_x: bool,
    /// Some component touches both y walls.
    pub spans_y: bool,
    /// Open area of the components that span x or y once the gaps between neighbours that
    /// carry no force (open contacts and near misses) are passable (the joint view of pores
    /// and open contacts), over the box area.
    pub joint_spanning_fraction: Real,
    /// In the joint view, some component touches both x walls.
    pub joint_spans_x: bool,
    /// In the joint view, some component touches both y walls.
    pub joint_spans_y: bool,
    /// Every open component, largest first (ties in grid order).
    pub components: Vec<Component>,
}

impl Channels {
    /// `none`, `x`, `y` or `xy`: the directions the pore space spans.
    pub fn spans(&self) -> &'static str {
        spans_name(self.spans_x, self.spans_y)
    }
    /// `none`, `x`, `y` or `xy`: the directions the joint view spans.
    pub fn joint_spans(&self) -> &'static str {
        spans_name(self.joint_spans_x, self.joint_spans_y)
    }
}

fn spans_name(x: bool, y: bool) -> &'static str {
    match (x, y) {
        (false, false) => "none",
        (true, false) => "x",
        (false, true) => "y",
        (true, true) => "xy",
    }
}

/// The fraction of `forces` (contact force magnitudes) below `threshold` times their mean: the
/// open contacts of the force-based view (`None` without contacts).
pub fn open_contact_fraction(forces: &[Real], threshold: Real) -> Option<Real> {
    if forces.is_empty() {
        return None;
    }
    let mean = forces.iter().sum::<Real>() / forces.len() as Real;
    let open = forces.iter().filter(|&&f| f < threshold * mean).count();
    Some(open as Real / forces.len() as Real)
}

/// The pairs `(i, j)` of `contacts` (pair and force magnitude) whose force is at least
/// `threshold` times the mean: the closed contacts, the complement of the open ones of
/// [`open_contact_fraction`].
pub fn closed_pairs(contacts: &[(u32, u32, Real)], threshold: Real) -> Vec<(u32, u32)> {
    if contacts.is_empty() {
        return Vec::new();
    }
    let mean = contacts.iter().map(|c| c.2).sum::<Real>() / contacts.len() as Real;
    contacts
        .iter()
        .filter(|c| !(c.2 < threshold * mean))
        .map(|c| (c.0, c.1))
        .collect()
}

/// Every [`Component::spans`] value.
pub const SPANS: &[&str] = &["none", "x", "y", "xy"];

thread_local! {
    static RUNS: Cell<u64> = const { Cell::new(0) };
}

/// How many analyses this thread has run (tests check that a sweep that does not ask for the
/// analysis runs none).
pub fn analyses_on_this_thread() -> u64 {
    RUNS.with(|c| c.get())
}

/// The open channels of `pack` for a probe of diameter `probe`, with contact range `dc`.
///
/// `closed` are the membrane pairs whose contacts carry force (at least the threshold): the
/// joint view ([`Channels::joint_spans_x`]) lets the probe through the gap of every other
/// pair of neighbouring membranes, open contacts and near misses alike (neither carries
/// force, so a solute can pass by pushing them apart).
pub fn analyse(pack: &Packing, dc: Real, probe: Real, closed: &[(u32, u32)]) -> Channels {
    analyse_on_grid(
        pack,
        dc,
        probe,
        closed,
        0.5 * (dc + probe) / DEFAULT_CELLS_PER_R,
    )
}

/// [`analyse`] on a grid of spacing at most `cell` (and coarser where it would exceed
/// [`MAX_CELLS`]): [`analyse`] uses `R / DEFAULT_CELLS_PER_R`; a finer grid converges the open area further (the
/// grid-refinement tests compare the two).
pub fn analyse_on_grid(
    pack: &Packing,
    dc: Real,
    probe: Real,
    closed: &[(u32, u32)],
    cell: Real,
) -> Channels {
    RUNS.with(|c| c.set(c.get() + 1));
    let (lx, ly) = pack.sides();
    let r = 0.5 * (dc + probe);
    let mut h = cell;
    if !(h > 0.0) || (lx / h).ceil() * (ly / h).ceil() > MAX_CELLS as Real {
        h = (lx * ly / MAX_CELLS as Real).sqrt() * 1.001;
    }
    // the cells tile the box exactly (a grid that overhung the walls would count its overhang
    // as open): spacings at most h, a whole number of cells along each side
    let nx = ((lx / h).ceil() as usize).max(1);
    let ny = ((ly / h).ceil() as usize).max(1);
    let grid = Grid {
        hx: lx / nx as Real,
        hy: ly / ny as Real,
        nx,
        ny,
    };
    let h = grid.hx.max(grid.hy);
    let mut solid = vec![false; nx * ny];
    let all = Window::all(&grid);
    for k in 0..pack.n_membranes {
        fill_polygon(pack.membrane(k), &grid, all, &mut solid);
    }
    // open: outside every polygon and at least R from every segment
    let mut open: Vec<bool> = solid.iter().map(|&s| !s).collect();
    for k in 0..pack.n_membranes {
        near_ring(pack.membrane(k), &grid, all, r, |c| open[c] = false);
    }
    let components = label(&open, &grid);
    let box_area = lx * ly;
    let open_area: Real = components.iter().map(|c| c.area).fold(0.0, |a, b| a + b);
    let spanning = spanning_area(&components);
    // the joint view: the gaps of the neighbours that carry no force are passable
    let mut closed: Vec<(u32, u32)> = closed.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
    closed.sort_unstable();
    let mut gates = 0usize;
    for (a, b) in neighbours(pack, r + 2.0 * h) {
        if closed.binary_search(&(a as u32, b as u32)).is_err() {
            gates += open_gate(pack, a, b, r, &grid, &solid, &mut open);
        }
    }
    let joint = if gates == 0 {
        components.clone()
    } else {
        label(&open, &grid)
    };
    Channels {
        probe,
        open_contacts: None,
        cell: h,
        open_fraction: open_area / box_area,
        spanning_fraction: spanning / box_area,
        spans_x: components.iter().any(Component::spans_x),
        spans_y: components.iter().any(Component::spans_y),
        joint_spanning_fraction: spanning_area(&joint) / box_area,
        joint_spans_x: joint.iter().any(Component::spans_x),
        joint_spans_y: joint.iter().any(Component::spans_y),
        components,
    }
}

/// The cell grid of one analysis, tiling the box `[0, nx hx] x [0, ny hy]`: cell (i, j) has its
/// centre at ((i + 1/2) hx, (j + 1/2) hy).
struct Grid {
    hx: Real,
    hy: Real,
    nx: usize,
    ny: usize,
}

/// A rectangle of cells `[i0, i0 + nx) x [j0, j0 + ny)` of a [`Grid`], with masks of its own.
#[derive(Clone, Copy)]
struct Window {
    i0: usize,
    j0: usize,
    nx: usize,
    ny: usize,
}

impl Window {
    fn all(g: &Grid) -> Window {
        Window {
            i0: 0,
            j0: 0,
            nx: g.nx,
            ny: g.ny,
        }
    }
}

/// Area of the components that span x or y.
fn spanning_area(components: &[Component]) -> Real {
    components
        .iter()
        .filter(|c| c.spans_x() || c.spans_y())
        .map(|c| c.area)
        .fold(0.0, |a, b| a + b)
}

/// The pairs `(a, b)`, `a < b`, of membranes whose bounding boxes come within `2 pad` of each
/// other (every pair with a gap a probe could be stopped by, and a few more), by sort and
/// sweep over the boxes' x extents: O(N log N + pairs).
fn neighbours(pack: &Packing, pad: Real) -> Vec<(usize, usize)> {
    let mut boxes: Vec<(Real, Real, Real, Real, usize)> = (0..pack.n_membranes)
        .filter_map(|k| {
            let ring = pack.membrane(k);
            let (mut x0, mut y0, mut x1, mut y1) = (
                Real::INFINITY,
                Real::INFINITY,
                Real::NEG_INFINITY,
                Real::NEG_INFINITY,
            );
            for p in ring {
                (x0, y0, x1, y1) = (x0.min(p.x), y0.min(p.y), x1.max(p.x), y1.max(p.y));
            }
            [x0, y0, x1, y1].iter().all(|v| v.is_finite()).then_some((
                x0 - pad,
                y0 - pad,
                x1 + pad,
                y1 + pad,
                k,
            ))
        })
        .collect();
    boxes.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.4.cmp(&b.4)));
    let mut out = Vec::new();
    for (i, a) in boxes.iter().enumerate() {
        for b in &boxes[i + 1..] {
            if b.0 > a.2 {
                break;
            }
            if b.1 <= a.3 && a.1 <= b.3 {
                out.push((a.4.min(b.4), a.4.max(b.4)));
            }
        }
    }
    out.sort_unstable();
    out
}

/// The 4-connected components of `open`, largest first (ties in grid order).
fn label(open: &[bool], g: &Grid) -> Vec<Component> {
    let (nx, ny) = (g.nx, g.ny);
    let mut label = vec![u32::MAX; nx * ny];
    let mut components: Vec<(usize, Component)> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..nx * ny {
        if !open[start] || label[start] != u32::MAX {
            continue;
        }
        let id = components.len() as u32;
        let mut cells = 0usize;
        let mut walls = [false; 4];
        label[start] = id;
        stack.push(start);
        while let Some(c) = stack.pop() {
            cells += 1;
            let (i, j) = (c % nx, c / nx);
            walls[0] |= i == 0;
            walls[1] |= i + 1 == nx;
            walls[2] |= j == 0;
            walls[3] |= j + 1 == ny;
            let mut visit = |n: usize| {
                if open[n] && label[n] == u32::MAX {
                    label[n] = id;
                    stack.push(n);
                }
            };
            if i > 0 {
                visit(c - 1);
            }
            if i + 1 < nx {
                visit(c + 1);
            }
            if j > 0 {
                visit(c - nx);
            }
            if j + 1 < ny {
                visit(c + nx);
            }
        }
        components.push((
            start,
            Component {
                area: cells as Real * g.hx * g.hy,
                walls,
            },
        ));
    }
    components.sort_by(|a, b| b.1.area.total_cmp(&a.1.area).then(a.0.cmp(&b.0)));
    components.into_iter().map(|c| c.1).collect()
}

/// Opens the gap between membranes `a` and `b`: every cell outside all
/// membranes whose centre is closer than `R` plus a cell to both of them (the thin gap of the
/// contact and its mouths, up to where the pore space proper begins, so that the two overlap),
/// by exact distances to each ring's segments in the window of the pair's bounding box widened
/// by `R` and two cells. Returns the cells it opened.
fn open_gate(
    pack: &Packing,
    a: usize,
    b: usize,
    r: Real,
    g: &Grid,
    solid: &[bool],
    open: &mut [bool],
) -> usize {
    if a >= pack.n_membranes || b >= pack.n_membranes || a == b {
        return 0;
    }
    let (ra, rb) = (pack.membrane(a), pack.membrane(b));
    let (mut lo, mut hi) = (
        Vec2::new(Real::INFINITY, Real::INFINITY),
        Vec2::new(Real::NEG_INFINITY, Real::NEG_INFINITY),
    );
    for p in ra.iter().chain(rb) {
        lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    if !(lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite()) {
        return 0;
    }
    let h = g.hx.max(g.hy);
    let pad = r + 2.0 * h;
    let cell = |v: Real, s: Real, n: usize| ((v / s).floor().max(0.0) as usize).min(n);
    let (i0, i1) = (
        cell(lo.x - pad, g.hx, g.nx),
        cell(hi.x + pad, g.hx, g.nx - 1) + 1,
    );
    let (j0, j1) = (
        cell(lo.y - pad, g.hy, g.ny),
        cell(hi.y + pad, g.hy, g.ny - 1) + 1,
    );
    if i0 >= i1 || j0 >= j1 {
        return 0;
    }
    let w = Window {
        i0,
        j0,
        nx: i1 - i0,
        ny: j1 - j0,
    };
    // cells whose centre lies within R plus a cell of the ring's segments
    let near = |ring: &[Vec2]| {
        let mut m = vec![false; w.nx * w.ny];
        near_ring(ring, g, w, r + h, |k| m[k] = true);
        m
    };
    let (na, nb) = (near(ra), near(rb));
    let mut opened = 0;
    for j in 0..w.ny {
        for i in 0..w.nx {
            let c = (j + w.j0) * g.nx + i + w.i0;
            let k = j * w.nx + i;
            if !solid[c] && !open[c] && na[k] && nb[k] {
                open[c] = true;
                opened += 1;
            }
        }
    }
    opened
}

/// Marks the cells whose centres lie inside the closed polygon `ring` (even-odd rule along each
/// row of cell centres).
/// `solid` is the mask of window `w` of grid `g`.
fn fill_polygon(ring: &[Vec2], g: &Grid, w: Window, solid: &mut [bool]) {
    let (hx, hy) = (g.hx, g.hy);
    let (nx, ny) = (w.i0 + w.nx, w.j0 + w.ny);
    let n = ring.len();
    let (mut lo, mut hi) = (Real::INFINITY, Real::NEG_INFINITY);
    for p in ring {
        lo = lo.min(p.y);
        hi = hi.max(p.y);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return;
    }
    // rows whose centre y = (j + 1/2) hy lies in [lo, hi]
    let j0 = ((lo / hy - 0.5).ceil().max(w.j0 as Real)) as usize;
    let j1 = ((hi / hy - 0.5).floor().min(ny as Real - 1.0)).max(-1.0);
    if j1 < w.j0 as Real {
        return;
    }
    let mut xs = Vec::new();
    for j in j0..=j1 as usize {
        let y = (j as Real + 0.5) * hy;
        xs.clear();
        for s in 0..n {
            let (a, b) = (ring[s], ring[(s + 1) % n]);
            // half-open in y, so that a vertex on the row counts once
            if (a.y <= y) != (b.y <= y) {
                xs.push(a.x + (y - a.y) / (b.y - a.y) * (b.x - a.x));
            }
        }
        xs.sort_by(Real::total_cmp);
        for pair in xs.chunks_exact(2) {
            // cells whose centre x = (i + 1/2) hx lies in [pair[0], pair[1]]
            let i0 = (pair[0] / hx - 0.5).ceil().max(w.i0 as Real) as usize;
            let i1 = (pair[1] / hx - 0.5).floor().min(nx as Real - 1.0);
            if i1 < w.i0 as Real {
                continue;
            }
            for i in i0..=i1 as usize {
                solid[(j - w.j0) * w.nx + i - w.i0] = true;
            }
        }
    }
}

/// Calls `hit(k)` for every cell `k` of window `w` (row-major in the window) whose centre lies
/// closer than `radius` to a segment of the closed polygon `ring` (exact point-to-segment
/// distance; a cell near a vertex may be reported twice). Each segment visits the cells of its
/// bounding box widened by `radius`.
fn near_ring(ring: &[Vec2], g: &Grid, w: Window, radius: Real, mut hit: impl FnMut(usize)) {
    let (hx, hy) = (g.hx, g.hy);
    let r2 = radius * radius;
    let n = ring.len();
    let (i_end, j_end) = ((w.i0 + w.nx) as Real - 1.0, (w.j0 + w.ny) as Real - 1.0);
    for s in 0..n {
        let (a, b) = (ring[s], ring[(s + 1) % n]);
        if !(a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()) {
            continue;
        }
        // cells whose centre (i + 1/2) h lies in the widened box
        let span = |lo: Real, hi: Real, h: Real, first: usize, last: Real| {
            let i0 = (lo / h - 0.5).ceil().max(first as Real);
            let i1 = (hi / h - 0.5).floor().min(last);
            (i0, i1)
        };
        let (i0, i1) = span(
            a.x.min(b.x) - radius,
            a.x.max(b.x) + radius,
            hx,
            w.i0,
            i_end,
        );
        let (j0, j1) = span(
            a.y.min(b.y) - radius,
            a.y.max(b.y) + radius,
            hy,
            w.j0,
            j_end,
        );
        if i0 > i1 || j0 > j1 {
            continue;
        }
        let ab = b - a;
        let len2 = ab.dot(ab);
        for j in j0 as usize..=j1 as usize {
            let y = (j as Real + 0.5) * hy;
            for i in i0 as usize..=i1 as usize {
                let p = Vec2::new((i as Real + 0.5) * hx, y);
                let ap = p - a;
                let t = if len2 > 0.0 {
                    (ap.dot(ab) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let d = ap - ab * t;
                if d.dot(d) < r2 {
                    hit((j - w.j0) * w.nx + i - w.i0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cells reported near a ring are exactly those whose centre is closer than the radius
    /// to one of its segments (brute force over every cell and segment), in a window.
    #[test]
    fn near_ring_is_exact() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
        let g = Grid {
            hx: 0.07,
            hy: 0.061,
            nx: 60,
            ny: 50,
        };
        for trial in 0..20 {
            let ring: Vec<Vec2> = (0..7)
                .map(|_| Vec2::new(rng.random::<Real>() * 4.4 - 0.1, rng.random::<Real>() * 3.6))
                .collect();
            let radius = 0.05 + 0.3 * rng.random::<Real>();
            let w = Window {
                i0: 3 + trial,
                j0: 5,
                nx: 40,
                ny: 30 + trial,
            };
            let mut got = vec![false; w.nx * w.ny];
            near_ring(&ring, &g, w, radius, |k| got[k] = true);
            for (k, &got) in got.iter().enumerate() {
                let (i, j) = (k % w.nx + w.i0, k / w.nx + w.j0);
                let p = Vec2::new((i as Real + 0.5) * g.hx, (j as Real + 0.5) * g.hy);
                let want = (0..ring.len()).any(|s| {
                    let (a, b) = (ring[s], ring[(s + 1) % ring.len()]);
                    let ab = b - a;
                    let t = ((p - a).dot(ab) / ab.dot(ab)).clamp(0.0, 1.0);
                    let d = p - a - ab * t;
                    d.dot(d) < radius * radius
                });
                assert_eq!(got, want, "trial {trial} cell ({i}, {j})");
            }
        }
    }
}
