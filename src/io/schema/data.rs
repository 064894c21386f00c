//! The tables every replica writes, each declared once with [`table!`](crate::table), and their
//! list ([`DataTable`]).

use super::*;

crate::table_list! {
    /// The tables every replica writes, in write order (`replicas` last: its file marks the
    /// replica as done).
    pub enum DataTable {
        /// Point positions at chosen records (where the sweep asks for them).
        Snapshots = Snapshots,
        /// One row per record and contacting membrane pair.
        Contacts = Contacts,
        /// One row per record and membrane.
        Membranes = Membranes,
        /// One row per record and open component of the pore space (where the sweep asks for
        /// it).
        Channels = Channels,
        /// One row per record.
        Steps = Steps,
        /// One row per replica.
        Replicas = Replicas,
    }
}

impl DataTable {
    /// The table's own columns (after the identity and parameter columns).
    pub fn columns(self) -> Vec<ColumnDef> {
        self.own_columns()
    }
}

crate::table! {
    /// The `replicas` table: how each replica ended.
    pub struct Replicas / ReplicasRow ("replicas", "one row per replica") {
        /// `done` or `failed`.
        status: Cat = "category" in ["done", "failed"],
        /// Stop reason: converged, max_steps (some relaxation ran out of relax.max_steps), ramped, budget (finite relaxation), burst, tangled, diverged, placement.
        stop: Cat = "category" in replica_stops(),
        /// The stop reason with its message.
        stop_message: String = "text",
        /// Records written.
        n_records: i32 = "count",
        /// Relaxations that ran out of steps.
        n_unconverged: i32 = "count",
        /// Integration steps in total.
        total_steps: i64 = "count",
        /// Integration steps times points.
        point_steps: i64 = "count",
        /// P*l0 at which a fatal stop happened.
        failed_at_p_l0: Option<f64> = "F",
        /// Bulk modulus K = -V dp_w/dV of the compression protocol, at the strain dL/L.
        bulk_modulus: Option<f64> = "F/r0",
        /// The same at half the strain (linearity check).
        bulk_modulus_half: Option<f64> = "F/r0",
        /// Membrane pairs in contact at one end of the strain step and not at the other.
        bulk_contact_changes: Option<i32> = "count",
        /// `ok`, `rearranged` (contacts changed across the step) or `nonlinear` (the two strains differ by more than 10%); null without compression.
        bulk_flag: Option<crate::protocol::BulkFlag> = "category",
        /// The fractions of record.onset, in order (the same list in every row of a sweep).
        onset_fraction: Vec<Option<f64>> = "1",
        /// Per fraction: P*l0 where the wall force first reaches that fraction of its value at the last inflation record, interpolated linearly between the two bracketing records (null when the last wall force is zero).
        onset_p_l0: Vec<Option<f64>> = "F",
        /// Per fraction: Z at that crossing, interpolated the same way.
        onset_z: Vec<Option<f64>> = "contacts/membrane",
        /// Shear modulus G = (d(p_y - p_x)/d gamma) / 2 of the pure-shear protocol, at the strain g.
        shear_modulus: Option<f64> = "F/r0",
        /// The same at half the strain (linearity check).
        shear_modulus_half: Option<f64> = "F/r0",
        /// Membrane pairs in contact at one end of the shear step and not at the other.
        shear_contact_changes: Option<i32> = "count",
        /// `ok`, `rearranged` or `nonlinear` (the two strains differ by more than 10% of G and by more than 0.01 E/(2 r0)); null without shear.
        shear_flag: Option<crate::protocol::BulkFlag> = "category",
        /// The engine's physics version.
        physics_version: i32 = "version",
        /// Wall-clock seconds of the simulation (timing: differs between reruns).
        wall_time_s: f64 = "s",
        /// When the replica finished (timing: differs between reruns).
        finished_at: Utc = "UTC",
    }
}

crate::table! {
    /// The `steps` table: one row per recorded pressure step.
    pub struct Steps / StepsRow ("steps", "one row per record") {
        /// Position in the record sequence (0, 1, ...).
        step: i32 = "index",
        /// `inflate`, `compress` or `shear`.
        stage: crate::protocol::Stage = "category",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Box side at this record (L, or L(1 -+ dL/L) while compressing).
        box_current: f64 = "r0",
        /// Pure-shear factor s of the box (sides box_current s and box_current / s; 1 but while shearing).
        box_shear: f64 = "1",
        /// Probe diameter w of the open-channel analysis (null when record.channels is off).
        pore_probe: Option<f64> = "r0",
        /// Area where a probe's centre fits (clear of every membrane by (d_c + w)/2), over the box area.
        pore_open_fraction: Option<f64> = "1",
        /// The part of it in components that touch two opposite walls, over the box area.
        pore_spanning_fraction: Option<f64> = "1",
        /// Open components of the pore space.
        pore_components: Option<i32> = "count",
        /// Which pairs of opposite walls an open component joins: none, x, y or xy.
        pore_spans: Option<Cat> = "category" in crate::channels::SPANS,
        /// Fraction of the contacts carrying less than record.open_force times the mean contact force (null without contacts or without the analysis).
        open_contact_fraction: Option<f64> = "1",
        /// Joint view (pores plus the gaps of open contacts, which a solute can pass): which pairs of opposite walls an open component joins.
        joint_spans: Option<Cat> = "category" in crate::channels::SPANS,
        /// Joint view: open area of the components that join two opposite walls, over the box area.
        joint_spanning_fraction: Option<f64> = "1",
        /// Total normal wall force F_w (sum of the four walls).
        f_wall: f64 = "F",
        /// Normal force on the wall x = 0.
        f_wall_left: f64 = "F",
        /// Normal force on the wall x = L.
        f_wall_right: f64 = "F",
        /// Normal force on the wall y = 0.
        f_wall_bottom: f64 = "F",
        /// Normal force on the wall y = L.
        f_wall_top: f64 = "F",
        /// Wall pressure p_w = F_w / (2 (L_x + L_y)), F_w / (4 L) in a square box.
        p_wall: f64 = "F/r0",
        /// Net inflation force over all membranes, x (zero under law area).
        f_inflation_net_x: f64 = "F",
        /// Net inflation force over all membranes, y.
        f_inflation_net_y: f64 = "F",
        /// Area fraction tau = sum a_i / L^2.
        area_fraction: f64 = "1",
        /// Porosity 1 - tau.
        porosity: f64 = "1",
        /// Mean membrane area.
        area_mean: f64 = "r0^2",
        /// Mean membrane-membrane contacts per membrane.
        z: f64 = "contacts/membrane",
        /// Mean wall contacts per membrane.
        z_wall: f64 = "wall contacts/membrane",
        /// Contacting membrane pairs.
        n_contacts: i32 = "count",
        /// Mean contact force magnitude (0 without contacts).
        f_contact_mean: f64 = "F",
        /// Largest point force (how far from balance).
        residual: f64 = "F",
        /// Integration steps spent reaching this record.
        relax_steps: i64 = "count",
        /// Why the relaxation stopped: converged, max_steps (ran out of relax.max_steps: not relaxed, by accident), ramped, or budget (mode finite: the fixed step budget ended it, by design).
        stop: Cat = "category" in crate::relax::StopReason::RECORD_NAMES,
        /// Total energy (law area only; law l0 has none).
        energy: Option<f64> = "F*r0",
        /// Springs + contacts + walls energy.
        energy_elastic: f64 = "F*r0",
        /// Longest spring over its rest length.
        stretch_max: f64 = "l0",
        /// The replica ended with a fatal stop after this record.
        replica_failed: bool = "1",
    }
}

crate::table! {
    /// The `channels` table: one row per record and open component of the pore space
    /// (`record.channels`; see `crate::channels`).
    pub struct Channels / ChannelsRow ("channels", "one row per record and open component of the pore space") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Component index, largest first.
        component: i32 = "index",
        /// Area where a probe's centre fits in this component.
        area: f64 = "r0^2",
        /// Which pairs of opposite walls it joins: none, x, y or xy.
        spans: Cat = "category" in crate::channels::SPANS,
    }
}

crate::table! {
    /// The `membranes` table: one row per record and membrane.
    pub struct Membranes / MembranesRow ("membranes", "one row per record and membrane") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Membrane index.
        membrane: i32 = "index",
        /// Shoelace area a_i.
        area: f64 = "r0^2",
        /// Perimeter.
        perimeter: f64 = "r0",
        /// Reduced area N a_i / L^2.
        reduced_area: f64 = "1",
        /// Area centroid, x.
        cx: f64 = "r0",
        /// Area centroid, y.
        cy: f64 = "r0",
        /// Membranes it touches.
        n_contacts: i32 = "count",
        /// Walls it touches (0-4).
        n_wall_contacts: i32 = "count",
        /// Its surface is frictional: all for friction high, none for zero, the seeded fraction high_fraction for mixed under rules both and either; null under rule pairs (the law belongs to each pair, not to a membrane).
        frictional: Option<bool> = "flag",
        /// Predicted mean contact force F_a = abs(f(P, r_i)) / Z with r_i = sqrt(a_i / pi); null when Z = 0.
        f_a: Option<f64> = "F",
    }
}

crate::table! {
    /// The `contacts` table: one row per record and pair of membranes in contact (the force
    /// membrane j exerts on membrane i).
    pub struct Contacts / ContactsRow ("contacts", "one row per record and contacting membrane pair") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Z of the record.
        z: f64 = "contacts/membrane",
        /// First membrane (i < j).
        i: i32 = "index",
        /// Second membrane.
        j: i32 = "index",
        /// Force of j on i, x.
        fx: f64 = "F",
        /// Force of j on i, y.
        fy: f64 = "F",
        /// Magnitude of the force.
        f: f64 = "F",
        /// Component along the centroid line from i to j, positive when compressive.
        f_normal: f64 = "F",
        /// Component across the centroid line (signed).
        f_tangential: f64 = "F",
        /// Active contact terms (point pairs for law high, point-polygon terms for law zero).
        terms: i32 = "count",
        /// Contact law used, `high` or `zero`: `high` for every contact under friction high; under mixed, when both membranes are frictional (rule both), when either is (rule either), or when the pair is one of the seeded fraction (rule pairs).
        law: Cat = "category" in crate::observables::LAWS,
    }
}

crate::table! {
    /// The `snapshots` table: point positions at chosen records.
    pub struct Snapshots / SnapshotsRow ("snapshots", "one row per snapshot and point") {
        /// Record index (as in steps).
        step: i32 = "index",
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Membrane index.
        membrane: i32 = "index",
        /// Point index on its membrane (counter-clockwise).
        vertex: i32 = "index",
        /// Position, x.
        x: f64 = "r0",
        /// Position, y.
        y: f64 = "r0",
    }
}

/// The stop reasons of a replica: every stop reason, and `placement` (could not start).
pub fn replica_stops() -> Vec<&'static str> {
    let mut v = crate::relax::StopReason::RECORD_NAMES.to_vec();
    v.extend_from_slice(crate::relax::StopReason::FATAL_NAMES);
    v.push("placement");
    v
}
