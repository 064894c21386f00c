//! `softgrain render`, `movie`, `plot` and `report`: the pictures.

use crate::cli::args::{MovieArgs, PlotArgs, RenderArgs, ReportArgs};
use anyhow::{Context, Result, bail};

/// `softgrain render`.
pub fn render(a: RenderArgs) -> Result<()> {
    use crate::plot::render;
    let (id, label, frames) = render::load_frames(&a.dir, a.replica.as_deref())?;
    let picked: Vec<&render::Frame> = if a.p_l0.len() > 1 {
        a.p_l0
            .iter()
            .map(|&p| render::pick(&frames, None, Some(p)))
            .collect::<std::result::Result<_, _>>()?
    } else {
        vec![render::pick(&frames, a.step, a.p_l0.first().copied())?]
    };
    let base = a.out.clone().unwrap_or_else(|| {
        let name = if picked.len() > 1 {
            format!("packings-{id}")
        } else {
            format!("packing-{id}-{}", render::frame_name(picked[0]))
        };
        a.dir.join("plots").join(name)
    });
    if let Some(d) = base.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let out = a.figure.output(render::grid_size(picked.len()));
    for p in render::render_grid(&picked, &label, a.color, &base, &out)? {
        crate::outln!("{}", p.display());
    }
    Ok(())
}

/// `softgrain movie`.
pub fn movie(a: MovieArgs) -> Result<()> {
    use crate::plot::render;
    let (id, label, frames) = render::load_frames(&a.dir, a.replica.as_deref())?;
    let path = a
        .out
        .unwrap_or_else(|| a.dir.join("plots").join(format!("inflation-{id}.gif")));
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    crate::outln!(
        "{}",
        render::movie(&frames, &label, a.color, &path, a.delay)?.display()
    );
    Ok(())
}

/// `softgrain report`.
pub fn report(a: ReportArgs) -> Result<()> {
    crate::outln!("{}", crate::report::report(&a.dir)?.display());
    Ok(())
}

/// `softgrain plot`.
pub fn plot(a: PlotArgs) -> Result<()> {
    let mut output = a.figure.output((900, 640));
    output.only = (!a.only.is_empty()).then(|| a.only.clone());
    let opts = crate::plot::charts::PlotOptions {
        output,
        out_dir: a.out.clone(),
        area_p_l0: a.area_p_l0,
    };
    let files = crate::plot::charts::plot_dataset(&a.dir, &opts)?;
    if files.is_empty() && !a.only.is_empty() {
        bail!(
            "--only {}: no figure of that name in this dataset (names are the file stems of a full `softgrain plot`, such as curves, pf_z, bulk_modulus)",
            a.only.join(",")
        );
    }
    for p in files {
        crate::outln!("{}", p.display());
    }
    Ok(())
}
