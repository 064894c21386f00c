//! The aggregate tables (`<dir>/agg/<table>.parquet`), declared once for `aggregate`, which
//! writes them, and for `plot`, `fit` and users, who read them.
//!
//! Every aggregate table starts with the grid-point columns ([`super::schema::point_columns`]:
//! `point` and every parameter but the seed). The force tables then carry the [`FitGroups`]
//! columns (which pressure or Z bin, which normalisation), followed by their own.

use super::schema::{Cat, Table};
use crate::tails;

crate::table_list! {
    /// The aggregate tables, in write order.
    pub enum AggTable {
        /// Ensemble curves against P*l0 with theory.
        Curves = Curves,
        /// P(f) histograms.
        ForceHist = ForceHist [grouped],
        /// Tail fits.
        TailFits = TailFits [grouped],
        /// Reduced-area distributions.
        AreaDist = AreaDist,
        /// Reduced-area histograms.
        AreaHist = AreaHist,
        /// Bulk moduli.
        BulkModulus = BulkModulus,
        /// Onsets of wall force.
        Onset = Onset,
    }
}

impl AggTable {
    /// The columns after the grid point's: the force tables' start with the [`FitGroups`]
    /// columns.
    pub fn columns(self) -> Vec<super::schema::ColumnDef> {
        let mut v = if self.has_groups() {
            FitGroups::columns()
        } else {
            Vec::new()
        };
        v.extend(self.own_columns());
        v
    }

    /// The file of this table in the dataset `dir`.
    pub fn path(self, dir: &std::path::Path) -> std::path::PathBuf {
        dir.join("agg").join(format!("{}.parquet", self.name()))
    }
}

crate::choice! {
    /// How the contacts of a force group are binned (`bin_kind`).
    BinKind {
        /// Equal-width bins of the recorded pressures.
        Pressure = "p_l0",
        /// Bins of Z.
        Z = "z",
    }
}

crate::choice! {
    /// The force scale of a group (`normalisation`).
    Normalisation {
        /// f / <f> of its packing.
        Mean = "mean",
        /// f / F_a.
        Fa = "fa",
    }
}

crate::choice! {
    /// The bin edges of a force histogram (`scale`).
    HistScale {
        /// Equal widths.
        Lin = "lin",
        /// Equal widths in log f.
        Log = "log",
    }
}

crate::choice! {
    /// How a tail fit's cut f_min was chosen (`f_min_rule`).
    CutRule {
        /// One of the configured cuts.
        Fixed = "fixed",
        /// The cut that minimises the KS distance of the exp fit (FITS.md).
        KsMin = "ks_min",
    }
}

crate::table! {
    /// `curves`: ensemble means of the step observables against P*l0, with theory beside them.
    pub struct Curves / CurvesRow ("curves", "one row per grid point and recorded P*l0") {
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Replicas averaged.
        n_replicas: i32 = "count",
        /// Inflation records at this P*l0 that ran out of relax.max_steps: left out of the means (used with --include-unconverged, then counted in n_replicas).
        n_unconverged: i32 = "count",
        /// Mean over the replicas of the residual (largest point force) of their records: how far from force balance the packings are.
        residual_mean: f64 = "F",
        /// The largest of those residuals.
        residual_max: f64 = "F",
        /// Mean total wall force F_w over replicas.
        f_wall_mean: f64 = "F",
        /// Its standard error (null with one replica).
        f_wall_se: Option<f64> = "F",
        /// Mean porosity.
        porosity_mean: f64 = "1",
        /// Its standard error.
        porosity_se: Option<f64> = "1",
        /// Mean Z.
        z_mean: f64 = "contacts/membrane",
        /// Its standard error.
        z_se: Option<f64> = "contacts/membrane",
        /// Mean of the mean contact force.
        f_contact_mean_mean: f64 = "F",
        /// Its standard error.
        f_contact_mean_se: Option<f64> = "F",
        /// Mean over replicas of the weak-force fraction: the share of a packing's contacts carrying less than its mean contact force (null without the contacts table).
        weak_fraction_mean: Option<f64> = "1",
        /// Its standard error.
        weak_fraction_se: Option<f64> = "1",
        /// Mean membrane area.
        area_mean_mean: f64 = "r0^2",
        /// Its standard error.
        area_mean_se: Option<f64> = "r0^2",
        /// Mean wall pressure p_w.
        p_wall_mean: f64 = "F/r0",
        /// Its standard error.
        p_wall_se: Option<f64> = "F/r0",
        /// Replicas with the open-channel analysis (record.channels) at this pressure.
        pore_n_replicas: i32 = "count",
        /// Mean open pore fraction (pore_open_fraction of steps; null without the analysis).
        pore_open_mean: Option<f64> = "1",
        /// Its standard error.
        pore_open_se: Option<f64> = "1",
        /// Fraction of those replicas with an open path between two opposite walls.
        pore_spanning_replicas: Option<f64> = "1",
        /// Fraction of those replicas whose joint view (pores plus the gaps of open contacts) joins two opposite walls.
        joint_spanning_replicas: Option<f64> = "1",
        /// Mean fraction of open contacts (open_contact_fraction of steps, over the replicas with contacts).
        open_contact_mean: Option<f64> = "1",
        /// Its standard error.
        open_contact_se: Option<f64> = "1",
        /// Dilute space filling, exact: N (n/2) r_e^2 sin(2 pi/n) / L^2 for regular n-gons at the exact r_e (null at burst).
        tau_d_exact: Option<f64> = "1",
        /// Dilute space filling, the paper's circle form N pi r_e^2 / L^2 (exact r_e; null at burst).
        tau_d_paper: Option<f64> = "1",
        /// Dilute porosity 1 - tau_d_exact.
        porosity_d_exact: Option<f64> = "1",
        /// Dilute porosity 1 - tau_d_paper.
        porosity_d_paper: Option<f64> = "1",
        /// Equilibrium radius of an isolated regular n-gon, exact (null at burst).
        r_e_exact: Option<f64> = "r0",
        /// Equilibrium radius, the paper's large-n form r0 + P l r0 / (2 eps l0 sin(pi/n)).
        r_e_paper: f64 = "r0",
        /// P*l0 at which N isolated n-gons at the exact r_e fill the box (law l0).
        p_tau_exact: f64 = "F",
        /// The paper's P_tau l at which the dilute porosity (circle form) reaches zero.
        p_tau_paper: f64 = "F",
        /// P*l0 at which a square arrangement first touches the walls (exact r_e).
        p_q_exact: f64 = "F",
        /// The paper's wall force of the dense square arrangement on one wall, F_sq = P l n_w.
        f_sq_paper: f64 = "F",
        /// The paper's mean contact force F_a = abs(f(P, r)) / Z at the mean area and Z (null when Z = 0).
        f_a_paper: Option<f64> = "F",
    }
}

crate::table! {
    /// Which contacts a force group holds: a P*l0 or Z bin of one grid point, under one
    /// normalisation.
    pub struct FitGroups / FitGroupsRow ("fit_groups", "one row per force group") {
        /// `p_l0` (bins of the recorded pressures) or `z` (bins of Z).
        bin_kind: BinKind = "category",
        /// Bin index.
        bin_index: i32 = "index",
        /// Lower bin edge (P*l0 or Z).
        bin_lo: f64 = "F or contacts/membrane",
        /// Upper bin edge.
        bin_hi: f64 = "F or contacts/membrane",
        /// `mean` (f / <f> of its packing) or `fa` (f / F_a of its two membranes).
        normalisation: Normalisation = "category",
        /// Contacts in the group (zero-force contacts dropped).
        n_samples: i64 = "count",
        /// Mean residual (largest point force) of the group's records (every record that gave a force to the group).
        residual_mean: f64 = "F",
        /// The largest residual of those records.
        residual_max: f64 = "F",
        /// The largest residual relative to its record's force scale max(P*l0, 1e-3 E) (the scale relax.tol is relative to).
        residual_rel_max: f64 = "1",
    }
}

crate::table! {
    /// `force_hist` (after the grid-point and [`FitGroups`] columns): P(f) histograms.
    pub struct ForceHist / ForceHistRow ("force_hist", "one row per force group, scale and bin") {
        /// `lin` (equal-width bins) or `log` (equal bins per decade).
        scale: HistScale = "category",
        /// Bin index.
        bin: i32 = "index",
        /// Lower bin edge (normalised force).
        x_lo: f64 = "1",
        /// Upper bin edge.
        x_hi: f64 = "1",
        /// Contacts in the bin.
        count: i64 = "count",
        /// Probability density (integrates to 1 over the bins).
        density: f64 = "1",
        /// Fraction of contacts at or above the lower edge.
        ccdf: f64 = "1",
    }
}

crate::table! {
    /// `tail_fits` (after the grid-point and [`FitGroups`] columns in `agg/`; alone from
    /// `softgrain fit`): maximum-likelihood tail fits, long format (FITS.md).
    pub struct TailFits / TailFitsRow ("tail_fits", "one row per force group, cut and model") {
        /// Cut a of the tail x >= a (normalised force).
        f_min: f64 = "1",
        /// `fixed` or `ks_min` (the quantile cut minimising cexp's KS distance).
        f_min_rule: CutRule = "category",
        /// `exp`, `halfnorm`, `truncnorm` or `cexp`.
        model: Cat = "category" in tails::model_names(),
        /// Samples in the tail.
        n_tail: i64 = "count",
        /// Replicas (clusters) in the tail.
        n_replicas: i64 = "count",
        /// Name of the first parameter (lambda, sigma, mu, f0).
        p1_name: Cat = "category" in tails::param_names(),
        /// First parameter.
        p1: Option<f64> = "1",
        /// Its standard error from the observed Fisher information.
        p1_se: Option<f64> = "1",
        /// Lower end of its 95% cluster-bootstrap interval.
        p1_lo: Option<f64> = "1",
        /// Upper end of that interval.
        p1_hi: Option<f64> = "1",
        /// Name of the second parameter (sigma, beta; null for one-parameter models).
        p2_name: Option<Cat> = "category" in tails::param_names(),
        /// Second parameter.
        p2: Option<f64> = "1",
        /// Its standard error.
        p2_se: Option<f64> = "1",
        /// Lower end of its 95% cluster-bootstrap interval.
        p2_lo: Option<f64> = "1",
        /// Upper end of that interval.
        p2_hi: Option<f64> = "1",
        /// Log-likelihood of the tail sample.
        loglik: Option<f64> = "1",
        /// AIC = 2k - 2 loglik.
        aic: Option<f64> = "1",
        /// BIC = k ln n - 2 loglik.
        bic: Option<f64> = "1",
        /// AIC minus the smallest AIC of the cut.
        d_aic: Option<f64> = "1",
        /// BIC minus the smallest BIC of the cut.
        d_bic: Option<f64> = "1",
        /// KS distance of the tail against the fit.
        ks_d: Option<f64> = "1",
        /// Parametric-bootstrap p-value of the KS distance (refitting each draw; sequential, stopped at the boot_exceed-th exceedance).
        gof_p: Option<f64> = "1",
        /// Parametric-bootstrap draws the p-value used.
        n_boot: i64 = "count",
        /// The model this row is compared with.
        vs_model: Cat = "category" in tails::model_names(),
        /// Vuong's log-likelihood ratio R against vs_model.
        vuong_r: Option<f64> = "1",
        /// Normalised Vuong statistic R / (sigma sqrt n).
        vuong_r_norm: Option<f64> = "1",
        /// Two-sided Vuong p-value.
        vuong_p: Option<f64> = "1",
        /// Lower end of the 95% cluster-bootstrap interval of vuong_r_norm.
        vuong_norm_lo: Option<f64> = "1",
        /// Upper end of that interval.
        vuong_norm_hi: Option<f64> = "1",
        /// Nested likelihood-ratio p-value (cexp against exp).
        nested_lr_p: Option<f64> = "1",
        /// The better model by the pooled Vuong test (contacts taken as independent), or `inconclusive` when p >= 0.05 (null: no comparison was possible).
        verdict: Option<Cat> = "category" in tails::verdict_names(),
        /// The better model by replica clusters: this row's model when the 95% cluster-bootstrap interval of vuong_r_norm lies above 0, vs_model when below, `inconclusive` when it holds 0 (null without an interval). The verdict to quote: replicas, not contacts, are independent.
        cluster_verdict: Option<Cat> = "category" in tails::verdict_names(),
        /// Replicas (at least 10 tail samples each) whose own log-likelihood ratio, summed over their tail samples under the pooled fits, favours this row's model over vs_model (Vuong rows only).
        rep_llr_favour: Option<i64> = "count",
        /// Replicas that entered rep_llr_favour.
        rep_llr_n: Option<i64> = "count",
        /// Mean over replicas of per-replica fits of the first parameter.
        rep_p1_mean: Option<f64> = "1",
        /// Their standard deviation.
        rep_p1_sd: Option<f64> = "1",
        /// Replicas fitted (at least 10 tail samples each).
        rep_n: i64 = "count",
        /// `ok`, `too_few`, `bound_hit` or `no_converge`.
        status: tails::FitStatus = "category",
    }
}

crate::table! {
    /// `area_dist`: the distribution of reduced areas N a_i / L^2 per grid point and pressure.
    pub struct AreaDist / AreaDistRow ("area_dist", "one row per grid point and P*l0") {
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Membranes in the sample (over replicas).
        n: i64 = "count",
        /// Mean reduced area.
        reduced_area_mean: f64 = "1",
        /// Standard deviation of the reduced area.
        reduced_area_sd: f64 = "1",
        /// Mean of the maximum-likelihood Gaussian.
        gauss_mu: f64 = "1",
        /// Width of the maximum-likelihood Gaussian.
        gauss_sigma: f64 = "1",
        /// KS distance of the sample against that Gaussian.
        ks_d: f64 = "1",
    }
}

crate::table! {
    /// `area_hist`: histograms of reduced areas.
    pub struct AreaHist / AreaHistRow ("area_hist", "one row per grid point, P*l0 and bin") {
        /// Pressure force P*l0.
        p_l0: f64 = "F",
        /// Lower bin edge (reduced area).
        x_lo: f64 = "1",
        /// Upper bin edge.
        x_hi: f64 = "1",
        /// Membranes in the bin.
        count: i64 = "count",
        /// Probability density.
        density: f64 = "1",
    }
}

crate::table! {
    /// `bulk_modulus`: K from the compression protocol and G from the shear protocol, per grid
    /// point.
    pub struct BulkModulus / BulkModulusRow ("bulk_modulus", "one row per grid point with a compression or a shear") {
        /// Replicas whose bulk modulus is averaged (flag ok, or every one with --include-flagged-k).
        n_replicas: i32 = "count",
        /// Replicas whose bulk modulus is flagged rearranged or nonlinear (left out of the mean
        /// unless aggregated with --include-flagged-k).
        n_flagged: i32 = "count",
        /// P*l0 of the compression (the last of the schedule).
        p_l0: Option<f64> = "F",
        /// Mean K = -V dp_w/dV.
        k_mean: f64 = "F/r0",
        /// Its standard error.
        k_se: Option<f64> = "F/r0",
        /// K / E.
        k_over_e: f64 = "1/r0",
        /// Its standard error.
        k_over_e_se: Option<f64> = "1/r0",
        /// The free-energy prediction E / (2 r0).
        k_theory: f64 = "F/r0",
        /// Replicas whose shear modulus is averaged (flag ok, or every one with --include-flagged-k).
        g_n_replicas: i32 = "count",
        /// Replicas whose shear modulus is flagged rearranged or nonlinear.
        g_n_flagged: i32 = "count",
        /// Mean shear modulus G (NaN without shear).
        g_mean: f64 = "F/r0",
        /// Its standard error.
        g_se: Option<f64> = "F/r0",
        /// Mean over replicas of each replica's G / K, over the replicas whose K and G are both
        /// averaged (null without such a replica).
        g_over_k: Option<f64> = "1",
        /// Its standard error (null below two replicas).
        g_over_k_se: Option<f64> = "1",
        /// Replicas in g_over_k: K and G both averaged.
        g_over_k_n: i32 = "count",
        /// The free-energy prediction: 0 (pure shear changes no membrane's area).
        g_theory: f64 = "F/r0",
    }
}

crate::table! {
    /// `onset`: the onset of wall force per grid point and fraction of `record.onset`, from the
    /// replicas' `onset_*` columns.
    pub struct Onset / OnsetRow ("onset", "one row per grid point and onset fraction") {
        /// Fraction of the final wall force.
        fraction: f64 = "1",
        /// Replicas with an onset at this fraction.
        n_replicas: i32 = "count",
        /// Replicas without one (no wall force at their last inflation record).
        n_none: i32 = "count",
        /// Mean onset P*l0.
        p_l0_mean: Option<f64> = "F",
        /// Its standard error (null below two replicas).
        p_l0_se: Option<f64> = "F",
        /// The standard deviation over replicas.
        p_l0_sd: Option<f64> = "F",
        /// Mean Z at the onset.
        z_mean: Option<f64> = "contacts/membrane",
        /// Its standard error.
        z_se: Option<f64> = "contacts/membrane",
        /// The standard deviation over replicas.
        z_sd: Option<f64> = "contacts/membrane",
    }
}
