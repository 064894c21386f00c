//! Open channels through the pore space (MODEL.md section 6): whether a solute of diameter `w`
//! can pass between the membranes from one wall to the opposite one.
//!
//! The pore space is the box minus the membranes, each membrane thickened by half the contact
//! range `d_c` (two membranes in contact keep their polygons up to `d_c` apart, so the gap of a
//! contact is not pore space). A probe of diameter `w` can stand where the distance to every
//! membrane polygon, and to the inside of every membrane, is at least `R = (d_c + w) / 2`. On a
//! square grid of spacing `h` (at most `R / 4`): the membranes' interiors are rasterised by
//! scanlines, the exact Euclidean distance transform of that mask (P. F. Felzenszwalb and
//! D. P. Huttenlocher, *Distance transforms of sampled functions*, Theory of Computing 8, 415
//! (2012)) gives every cell's distance to the nearest membrane cell, the cells at distance
//! `>= R + h/2` are open (a boundary lies half a cell beyond its outermost cell centres on
//! average; the open region is right to about a cell), and their 4-connected components are
//! labelled. A component spans x when it
//! touches both walls x = 0 and x = L_x (y likewise). Cost O(cells + points) per record; the
//! analysis runs only for records of sweeps that ask for it (`record.channels`).

use crate::math::{Real, Vec2};
use crate::model::Packing;
use std::cell::Cell;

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
    /// Grid spacing h used.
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
    RUNS.with(|c| c.set(c.get() + 1));
    let (lx, ly) = pack.sides();
    let r = 0.5 * (dc + probe);
    let mut h = 0.25 * r;
    if (lx / h).ceil() * (ly / h).ceil() > MAX_CELLS as Real {
        h = (lx * ly / MAX_CELLS as Real).sqrt() * 1.001;
    }
    let nx = ((lx / h).ceil() as usize).max(1);
    let ny = ((ly / h).ceil() as usize).max(1);
    let grid = Grid { h, nx, ny };
    let mut solid = vec![false; nx * ny];
    for k in 0..pack.n_membranes {
        fill_polygon(pack.membrane(k), &grid, Window::all(&grid), &mut solid);
    }
    let d2 = distance2(&solid, nx, ny);
    // a membrane's boundary lies between its outermost cell centres and the next ones, half a
    // cell beyond on average: a cell is open when its centre is R from that boundary
    let need = (r / h + 0.5) * (r / h + 0.5);
    let mut open: Vec<bool> = d2.iter().map(|&d| d >= need).collect();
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

/// The cell grid of one analysis: cell (i, j) has its centre at ((i + 1/2) h, (j + 1/2) h).
struct Grid {
    h: Real,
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
    let (nx, ny, h) = (g.nx, g.ny, g.h);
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
                area: cells as Real * h * h,
                walls,
            },
        ));
    }
    components.sort_by(|a, b| b.1.area.total_cmp(&a.1.area).then(a.0.cmp(&b.0)));
    components.into_iter().map(|c| c.1).collect()
}

/// Opens the gap between membranes `a` and `b`: every cell outside all
/// membranes that is closer than `R` plus a cell to both of them (the thin gap of the contact
/// and its mouths, up to where the pore space proper begins, so that the two overlap). Each
/// membrane's distance is an exact transform of its own mask in the window of the pair's
/// bounding box widened by `R` and two cells. Returns the cells it opened.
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
    let pad = r + 2.0 * g.h;
    let cell = |v: Real, n: usize| ((v / g.h).floor().max(0.0) as usize).min(n);
    let (i0, i1) = (cell(lo.x - pad, g.nx), cell(hi.x + pad, g.nx - 1) + 1);
    let (j0, j1) = (cell(lo.y - pad, g.ny), cell(hi.y + pad, g.ny - 1) + 1);
    if i0 >= i1 || j0 >= j1 {
        return 0;
    }
    let w = Window {
        i0,
        j0,
        nx: i1 - i0,
        ny: j1 - j0,
    };
    let dist = |ring: &[Vec2]| {
        let mut m = vec![false; w.nx * w.ny];
        fill_polygon(ring, g, w, &mut m);
        distance2(&m, w.nx, w.ny)
    };
    let (da, db) = (dist(ra), dist(rb));
    let near = (r / g.h + 1.5) * (r / g.h + 1.5);
    let mut opened = 0;
    for j in 0..w.ny {
        for i in 0..w.nx {
            let c = (j + w.j0) * g.nx + i + w.i0;
            let k = j * w.nx + i;
            if !solid[c] && !open[c] && da[k] < near && db[k] < near {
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
    let h = g.h;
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
    // rows whose centre y = (j + 1/2) h lies in [lo, hi]
    let j0 = ((lo / h - 0.5).ceil().max(w.j0 as Real)) as usize;
    let j1 = ((hi / h - 0.5).floor().min(ny as Real - 1.0)).max(-1.0);
    if j1 < w.j0 as Real {
        return;
    }
    let mut xs = Vec::new();
    for j in j0..=j1 as usize {
        let y = (j as Real + 0.5) * h;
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
            // cells whose centre x = (i + 1/2) h lies in [pair[0], pair[1]]
            let i0 = (pair[0] / h - 0.5).ceil().max(w.i0 as Real) as usize;
            let i1 = (pair[1] / h - 0.5).floor().min(nx as Real - 1.0);
            if i1 < w.i0 as Real {
                continue;
            }
            for i in i0..=i1 as usize {
                solid[(j - w.j0) * w.nx + i - w.i0] = true;
            }
        }
    }
}

/// Squared distance, in cells, from every cell to the nearest solid cell (infinite when there is
/// none): the exact transform, one 1D lower-envelope pass along rows, then along columns.
fn distance2(solid: &[bool], nx: usize, ny: usize) -> Vec<Real> {
    const FAR: Real = 1e20;
    let mut g: Vec<Real> = solid.iter().map(|&s| if s { 0.0 } else { FAR }).collect();
    let mut f = Vec::new();
    let mut out = Vec::new();
    // rows
    for j in 0..ny {
        f.clear();
        f.extend_from_slice(&g[j * nx..(j + 1) * nx]);
        lower_envelope(&f, &mut out);
        g[j * nx..(j + 1) * nx].copy_from_slice(&out);
    }
    // columns
    for i in 0..nx {
        f.clear();
        f.extend((0..ny).map(|j| g[j * nx + i]));
        lower_envelope(&f, &mut out);
        for (j, v) in out.iter().enumerate() {
            g[j * nx + i] = *v;
        }
    }
    g.iter()
        .map(|&d| if d >= FAR { Real::INFINITY } else { d })
        .collect()
}

/// `out[q] = min_p (q - p)^2 + f[p]` (Felzenszwalb-Huttenlocher), with `f` large where there
/// is nothing.
fn lower_envelope(f: &[Real], out: &mut Vec<Real>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    let mut v = vec![0usize; n];
    let mut z = vec![0.0 as Real; n + 1];
    let mut k = 0usize;
    z[0] = Real::NEG_INFINITY;
    z[1] = Real::INFINITY;
    let sq = |x: usize| (x * x) as Real;
    for q in 1..n {
        loop {
            let p = v[k];
            let s = ((f[q] + sq(q)) - (f[p] + sq(p))) / (2.0 * (q as Real - p as Real));
            if s <= z[k] && k > 0 {
                k -= 1;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = Real::INFINITY;
                break;
            }
        }
    }
    let mut k = 0usize;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as Real {
            k += 1;
        }
        let p = v[k];
        let d = q as Real - p as Real;
        *o = d * d + f[p];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The transform equals brute force on random masks.
    #[test]
    fn distance_transform_is_exact() {
        use rand::{RngExt, SeedableRng};
        let mut g = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        for (nx, ny, p) in [
            (17usize, 9usize, 0.1),
            (30, 31, 0.02),
            (5, 40, 0.3),
            (8, 8, 0.0),
        ] {
            let solid: Vec<bool> = (0..nx * ny).map(|_| g.random::<f64>() < p).collect();
            let d = distance2(&solid, nx, ny);
            for (c, &got) in d.iter().enumerate() {
                let (i, j) = ((c % nx) as i64, (c / nx) as i64);
                let want = (0..nx * ny)
                    .filter(|&s| solid[s])
                    .map(|s| {
                        let (a, b) = ((s % nx) as i64 - i, (s / nx) as i64 - j);
                        (a * a + b * b) as Real
                    })
                    .fold(Real::INFINITY, Real::min);
                // integers in floating point: exact
                assert_eq!(
                    got.to_bits(),
                    want.to_bits(),
                    "{nx}x{ny} cell {c}: {got} against {want}"
                );
            }
        }
    }
}
