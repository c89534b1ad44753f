//! Figures and data files of the comparison harness: `convergence.svg`, `trajectory.svg`,
//! `results.json` and `log.csv` per problem, drawn with plotters' SVG backend (text is left to
//! the SVG viewer: no system fonts are needed at build or run time).

use crate::harness::{Comparison, SolverRun};
use crate::Error;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

const COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

fn out_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Output {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Check, before a run whose outputs go to the folder `dir`, that the folder can be made:
/// none of `dir` and its ancestors is an existing file (`--out results.json` for `compare`
/// or `mpc` gave `File exists (os error 17)` after the whole run). The folder itself is made
/// when the outputs are written.
pub fn check_out_folder(dir: &Path) -> Result<(), Error> {
    match file_in_the_way(dir) {
        Some(a) => Err(Error::Output {
            path: a.to_path_buf(),
            message: format!(
                "is a file, not a folder: --out names the folder for the outputs ('{}')",
                dir.display()
            ),
        }),
        None => Ok(()),
    }
}

/// The nearest existing one of `dir` and its ancestors, when it is not a folder (so `dir`
/// cannot be made).
fn file_in_the_way(dir: &Path) -> Option<&Path> {
    dir.ancestors().find(|a| a.exists()).filter(|a| !a.is_dir())
}

/// Check, before a run whose solution goes to the file `path`, that `path` is not an existing
/// folder (`solve --out DIR` gave `Is a directory (os error 21)` after the solves) and that
/// none of its ancestors is an existing file.
pub fn check_out_file(path: &Path) -> Result<(), Error> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        if let Some(a) = file_in_the_way(parent) {
            return Err(Error::Output {
                path: a.to_path_buf(),
                message: format!(
                    "is a file, not a folder: --out '{}' would be inside it",
                    path.display()
                ),
            });
        }
    }
    if path.is_dir() {
        return Err(Error::Output {
            path: path.to_path_buf(),
            message: "is a folder: --out names the JSON file for the solution".into(),
        });
    }
    Ok(())
}

/// Write `convergence.svg`, `trajectory.svg`, `results.json` and `log.csv` for one comparison
/// into `dir/<problem>/`. Returns the folder.
pub fn write_all(dir: &Path, c: &Comparison) -> Result<PathBuf, Error> {
    let folder = dir.join(&c.problem);
    std::fs::create_dir_all(&folder).map_err(|e| out_err(&folder, e))?;
    convergence_svg(&folder.join("convergence.svg"), c)?;
    trajectory_svg(&folder.join("trajectory.svg"), c)?;
    let json = serde_json::to_string_pretty(c).map_err(|e| out_err(&folder, e))?;
    let p = folder.join("results.json");
    std::fs::write(&p, json).map_err(|e| out_err(&p, e))?;
    let p = folder.join("log.csv");
    std::fs::write(&p, log_csv(c)).map_err(|e| out_err(&p, e))?;
    Ok(folder)
}

/// The per-iteration logs of every solver as CSV.
pub fn log_csv(c: &Comparison) -> String {
    let mut s = String::from(
        "problem,solver,iteration,cost_before,cost,gradient_norm,lambda,alpha,expected_reduction,actual_reduction,accepted,phase,time_ms,derivatives_ms,backward_ms,forward_ms,backward_passes\n",
    );
    for r in &c.solvers {
        for l in &r.log {
            let _ = writeln!(
                s,
                "{},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{:.6},{:.6},{:.6},{:.6},{}",
                c.problem,
                r.name,
                l.iteration,
                l.cost_before,
                l.cost,
                l.gradient_norm,
                l.lambda,
                l.alpha,
                l.expected_reduction,
                l.actual_reduction,
                l.accepted,
                match l.phase {
                    ddpkit_ocp::Phase::GaussNewton => "gauss-newton",
                    ddpkit_ocp::Phase::Exact => "exact",
                },
                l.time_ms,
                l.derivatives_ms,
                l.backward_ms,
                l.forward_ms,
                l.backward_passes
            );
        }
    }
    s
}

/// (iteration, cost) from the initial cost to the final one.
fn cost_history(r: &SolverRun) -> Vec<(f64, f64)> {
    let mut v = Vec::with_capacity(r.log.len() + 1);
    if let Some(first) = r.log.first() {
        v.push((0.0, first.cost_before));
    } else {
        v.push((0.0, r.cost));
    }
    for l in &r.log {
        v.push((l.iteration as f64, l.cost));
    }
    v
}

/// (iteration, ‖∇J‖∞) at each iteration's starting point, plus the final one.
fn gradient_history(r: &SolverRun) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = r
        .log
        .iter()
        .map(|l| ((l.iteration - 1) as f64, l.gradient_norm))
        .collect();
    v.push((r.iterations as f64, r.gradient_norm));
    v.retain(|(_, g)| g.is_finite() && *g > 0.0);
    v
}

fn log_range(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 1e-16..1.0;
    }
    // Decades, kept within [1e-300, 1e308] (10^ceil(log10 hi) is +∞ above 1e308, 10^floor of
    // a subnormal's log 0; plotters loops forever on such ends).
    let lo = 10f64.powf(lo.log10().floor()).clamp(1e-300, 1e307);
    let hi = 10f64.powf(hi.log10().ceil()).clamp(lo * 10.0, 1e308);
    lo..hi
}

/// `J − J_best` and `‖∇J‖∞` against the iteration, log scale, all solvers on the same axes.
pub fn convergence_svg(path: &Path, c: &Comparison) -> Result<(), Error> {
    let best = c
        .solvers
        .iter()
        .map(|r| r.cost)
        .fold(f64::INFINITY, f64::min);
    let floor = 1e-14 * best.abs().max(1.0);
    let gap: Vec<Vec<(f64, f64)>> = c
        .solvers
        .iter()
        .map(|r| {
            cost_history(r)
                .into_iter()
                .map(|(i, j)| (i, (j - best).max(floor)))
                .collect()
        })
        .collect();
    let grads: Vec<Vec<(f64, f64)>> = c.solvers.iter().map(gradient_history).collect();
    let max_iter = c
        .solvers
        .iter()
        .map(|r| r.iterations)
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let root = SVGBackend::new(path, (1100, 450)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| out_err(path, e))?;
    let root = root
        .titled(
            &format!("{}: convergence (J_best = {best:.10})", c.problem),
            ("sans-serif", 20),
        )
        .map_err(|e| out_err(path, e))?;
    let panels = root.split_evenly((1, 2));
    let series = [
        (&panels[0], &gap, "cost − best cost", "J − J_best"),
        (&panels[1], &grads, "gradient norm", "‖∇J‖∞"),
    ];
    for (area, data, caption, ydesc) in series {
        let yr = log_range(data.iter().flatten().map(|p| p.1));
        let mut chart = ChartBuilder::on(area)
            .caption(caption, ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0f64..max_iter, yr.log_scale())
            .map_err(|e| out_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("iteration")
            .y_desc(ydesc)
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(|e| out_err(path, e))?;
        for (i, (r, pts)) in c.solvers.iter().zip(data).enumerate() {
            let color = COLORS[i % COLORS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(|e| out_err(path, e))?
                .label(format!("{} ({} it)", r.name, r.iterations))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 2, color.filled())))
                .map_err(|e| out_err(path, e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| out_err(path, e))?;
    }
    root.present().map_err(|e| out_err(path, e))
}

/// The points of a line up to its first non-finite one: a failed rollout's states after the
/// failure are NaN (never reached), which plotters would draw along the chart's edge.
fn finite_prefix<'a, P: Copy + Into<(f64, f64)> + 'a>(
    pts: &'a [P],
) -> impl Iterator<Item = (f64, f64)> + 'a {
    pts.iter()
        .map(|&p| p.into())
        .take_while(|p: &(f64, f64)| p.0.is_finite() && p.1.is_finite())
}

fn range_of(values: impl Iterator<Item = f64>) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return -1.0..1.0;
    }
    axis(lo, hi)
}

/// An axis range over `[lo, hi]` that plotters can lay out: 5 % padding (at least 1e-9 of the
/// values' magnitude, and 1e-9), with finite ends and a finite span. Plotters' key-point search
/// loops forever on an infinite range, which values beyond ±9e307 (`hi − lo` overflows), near
/// ±f64::MAX (the padding overflows) or a time axis of `steps·dt` beyond f64::MAX made. The
/// ends are clamped to ±f64::MAX/4 first; what lies beyond is drawn off the chart.
fn axis(lo: f64, hi: f64) -> std::ops::Range<f64> {
    const LIM: f64 = f64::MAX / 4.0;
    let (lo, hi) = (lo.clamp(-LIM, LIM), hi.clamp(-LIM, LIM));
    let pad = (0.05 * (hi - lo))
        .max(1e-9 * lo.abs().max(hi.abs()))
        .max(1e-9);
    (lo - pad)..(hi + pad)
}

/// Polylines of one panel.
type Lines = Vec<Vec<(f64, f64)>>;

/// One panel of time series: for every solver, one line per component.
fn time_panel(
    area: &DrawingArea<SVGBackend<'_>, Shift>,
    path: &Path,
    caption: &str,
    ydesc: &str,
    c: &Comparison,
    series: &dyn Fn(&SolverRun) -> Lines,
) -> Result<(), Error> {
    let all: Vec<Vec<Vec<(f64, f64)>>> = c.solvers.iter().map(series).collect();
    let t_end = all
        .iter()
        .flatten()
        .flatten()
        .map(|p| p.0)
        .fold(0.0, f64::max)
        .max(1e-9);
    let yr = range_of(all.iter().flatten().flatten().map(|p| p.1));
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..t_end.min(f64::MAX / 4.0), yr)
        .map_err(|e| out_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("time [s]")
        .y_desc(ydesc)
        .draw()
        .map_err(|e| out_err(path, e))?;
    for (i, (r, lines)) in c.solvers.iter().zip(&all).enumerate() {
        let color = COLORS[i % COLORS.len()];
        // Later solvers are drawn thinner so that coinciding optima stay visible.
        let width = (3 - i.min(2)) as u32;
        for (j, pts) in lines.iter().enumerate() {
            let s = chart
                .draw_series(LineSeries::new(
                    finite_prefix(pts),
                    color.stroke_width(width),
                ))
                .map_err(|e| out_err(path, e))?;
            if j == 0 {
                s.label(r.name).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| out_err(path, e))
}

/// States and controls over time for every solver; for arms also the end-effector path against
/// the target (top view); for the pendulum the phase portrait.
pub fn trajectory_svg(path: &Path, c: &Comparison) -> Result<(), Error> {
    let dt = c.dt;
    let root = SVGBackend::new(path, (1200, 850)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| out_err(path, e))?;
    let root = root
        .titled(
            &format!("{}: optimal trajectories", c.problem),
            ("sans-serif", 20),
        )
        .map_err(|e| out_err(path, e))?;
    let panels = root.split_evenly((2, 2));
    // A run without a trajectory (e.g. `SolveResult::empty()`) has no state to size by.
    let nq = c
        .solvers
        .iter()
        .find_map(|r| r.solution.xs.first())
        .map_or(1, |x| x.len() / 2);
    let comp = |r: &SolverRun, idx: usize, of_u: bool| -> Vec<(f64, f64)> {
        if of_u {
            r.solution
                .us
                .iter()
                .enumerate()
                .map(|(k, u)| (k as f64 * dt, u[idx]))
                .collect()
        } else {
            r.solution
                .xs
                .iter()
                .enumerate()
                .map(|(k, x)| (k as f64 * dt, x[idx]))
                .collect()
        }
    };
    let nu = c
        .solvers
        .first()
        .and_then(|r| r.solution.us.first().map(|u| u.len()))
        .unwrap_or(0);
    time_panel(&panels[0], path, "positions q", "q [rad or m]", c, &|r| {
        (0..nq).map(|i| comp(r, i, false)).collect()
    })?;
    time_panel(
        &panels[1],
        path,
        "velocities v",
        "v [rad/s or m/s]",
        c,
        &|r| (nq..2 * nq).map(|i| comp(r, i, false)).collect(),
    )?;
    time_panel(&panels[2], path, "controls u", "u [N·m or N]", c, &|r| {
        (0..nu).map(|i| comp(r, i, true)).collect()
    })?;
    // Fourth panel: end-effector path (arms) or phase portrait (single-joint systems).
    let area = &panels[3];
    let (caption, xdesc, ydesc) = if c.target.is_some() {
        ("end-effector path, top view (x–y)", "x [m]", "y [m]")
    } else {
        ("phase portrait", "q", "v")
    };
    let curves: Vec<Vec<(f64, f64)>> = c
        .solvers
        .iter()
        .map(|r| match &r.ee_path {
            Some(p) => p.iter().map(|p| (p[0], p[1])).collect(),
            None => r.solution.xs.iter().map(|x| (x[0], x[nq])).collect(),
        })
        .collect();
    let mut xs: Vec<f64> = curves.iter().flatten().map(|p| p.0).collect();
    let mut ys: Vec<f64> = curves.iter().flatten().map(|p| p.1).collect();
    if let Some(t) = c.target {
        xs.push(t[0]);
        ys.push(t[1]);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(range_of(xs.into_iter()), range_of(ys.into_iter()))
        .map_err(|e| out_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(xdesc)
        .y_desc(ydesc)
        .draw()
        .map_err(|e| out_err(path, e))?;
    for (i, (r, pts)) in c.solvers.iter().zip(&curves).enumerate() {
        let color = COLORS[i % COLORS.len()];
        let width = (3 - i.min(2)) as u32;
        chart
            .draw_series(LineSeries::new(
                finite_prefix(pts),
                color.stroke_width(width),
            ))
            .map_err(|e| out_err(path, e))?
            .label(r.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    if let Some(t) = c.target {
        chart
            .draw_series(std::iter::once(Cross::new(
                (t[0], t[1]),
                8,
                BLACK.stroke_width(2),
            )))
            .map_err(|e| out_err(path, e))?
            .label("target p*")
            .legend(|(x, y)| Cross::new((x + 10, y), 6, BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| out_err(path, e))?;
    root.present().map_err(|e| out_err(path, e))
}

/// Target against end-effector path of a tracking run (top view, and height over time), as
/// `dir/name`.
pub fn tracking_svg(
    dir: &Path,
    name: &str,
    r: &crate::tracking::TrackingReport,
) -> Result<PathBuf, Error> {
    std::fs::create_dir_all(dir).map_err(|e| out_err(dir, e))?;
    let file = dir.join(name);
    let path = file.as_path();
    let root = SVGBackend::new(path, (1100, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| out_err(path, e))?;
    let root = root
        .titled(
            &match r.error_rms_after_1s {
                Some(e) => format!(
                    "MPC ({}): tracking error RMS {} after 1 s, solve median {:.2} ms",
                    r.solver,
                    crate::tracking::Millimetres(e),
                    r.solve_ms_median
                ),
                None => format!(
                    "MPC ({}): tracking error RMS {} (a run shorter than 1 s), solve median {:.2} ms",
                    r.solver,
                    crate::tracking::Millimetres(r.error_rms),
                    r.solve_ms_median
                ),
            },
            ("sans-serif", 18),
        )
        .map_err(|e| out_err(path, e))?;
    let panels = root.split_evenly((1, 2));
    let xs = r.ee_path.iter().chain(&r.targets).map(|p| p[0]);
    let ys = r.ee_path.iter().chain(&r.targets).map(|p| p[1]);
    let mut chart = ChartBuilder::on(&panels[0])
        .caption("top view (x–y)", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(range_of(xs), range_of(ys))
        .map_err(|e| out_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("x [m]")
        .y_desc("y [m]")
        .draw()
        .map_err(|e| out_err(path, e))?;
    let series: [(&str, &Vec<[f64; 3]>, RGBColor); 2] = [
        ("target p*(t)", &r.targets, COLORS[1]),
        ("end effector p(q(t))", &r.ee_path, COLORS[0]),
    ];
    for (label, pts, color) in series {
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p[0], p[1])),
                color.stroke_width(2),
            ))
            .map_err(|e| out_err(path, e))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| out_err(path, e))?;
    let period = r.period_ms * 1e-3;
    // Finite and > 0: 0 steps of an infinite period is NaN (`clamp` would keep it).
    let t_end = r.steps as f64 * period;
    let t_end = if t_end.is_nan() {
        1e-9
    } else {
        t_end.clamp(1e-9, f64::MAX / 4.0)
    };
    let zs = r.ee_path.iter().chain(&r.targets).map(|p| p[2]);
    let mut chart = ChartBuilder::on(&panels[1])
        .caption("height z over time", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..t_end, range_of(zs))
        .map_err(|e| out_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("time [s]")
        .y_desc("z [m]")
        .draw()
        .map_err(|e| out_err(path, e))?;
    for (label, pts, color) in series {
        chart
            .draw_series(LineSeries::new(
                pts.iter()
                    .enumerate()
                    .map(|(k, p)| (k as f64 * period, p[2])),
                color.stroke_width(2),
            ))
            .map_err(|e| out_err(path, e))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(|e| out_err(path, e))?;
    root.present().map_err(|e| out_err(path, e))?;
    Ok(dir.join(name))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::harness::SolverRun;
    use ddpkit_ocp::SolveResult;

    /// A run that holds no trajectory (`SolveResult::empty()`) plots as empty panels instead of
    /// panicking on `xs[0]`.
    #[test]
    fn trajectory_plot_of_an_empty_run() {
        let run = SolverRun {
            name: "ilqr",
            status: "iteration-limit",
            status_detail: String::new(),
            converged: false,
            iterations: 0,
            cost: f64::NAN,
            gradient_norm: f64::NAN,
            solve_ms: 0.0,
            ms_per_iteration: 0.0,
            final_state: Vec::new(),
            final_ee_position: None,
            ee_path: None,
            log: Vec::new(),
            solution: SolveResult::empty(),
        };
        let c = Comparison {
            problem: "empty".into(),
            dt: 0.01,
            target: None,
            solvers: vec![run],
        };
        let path = std::env::temp_dir().join(format!("ddpkit_empty_{}.svg", std::process::id()));
        trajectory_svg(&path, &c).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.contains("empty: optimal trajectories"), "{svg}");
        std::fs::remove_file(&path).unwrap();
    }

    /// Axis ranges stay finite, with a finite, non-zero span, for any finite data (plotters'
    /// key-point search loops forever on an infinite range: before session 23 values beyond
    /// ±9e307 or near f64::MAX hung `ddpkit mpc` in its plot).
    #[test]
    fn axis_ranges_are_finite_for_extreme_values() {
        let big = f64::MAX;
        for (lo, hi) in [
            (-9e307, 9e307),
            (1.75e308, 1.75e308),
            (0.0, big),
            (-big, -big),
            (-big, big),
            (1e300, 1e300),
            (0.0, 0.0),
            (-1e-300, 5e-324),
        ] {
            let r = range_of([lo, hi].into_iter());
            let span = r.end - r.start;
            assert!(
                r.start.is_finite() && r.end.is_finite() && span.is_finite() && span > 0.0,
                "[{lo}, {hi}] → {r:?}"
            );
            // The data inside unless clamped (only beyond ±f64::MAX/4).
            if lo.abs().max(hi.abs()) <= big / 4.0 {
                assert!(r.start < lo && r.end > hi, "[{lo}, {hi}] → {r:?}");
            }
        }
        // Ordinary data: 5 % padding.
        assert_eq!(range_of([0.0, 10.0].into_iter()), -0.5..10.5);
        for (lo, hi) in [(5e-324, 5e-324), (1e-310, big), (big, big), (1.0, 1.0)] {
            let r = log_range([lo, hi].into_iter());
            assert!(
                r.start > 0.0 && r.end.is_finite() && r.end > r.start,
                "[{lo}, {hi}] → {r:?}"
            );
        }
        assert_eq!(log_range([0.003, 40.0].into_iter()), 1e-3..100.0);
    }
}
