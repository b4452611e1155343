//! PNG figures mirroring the paper's Figures 1, 2 and 3 (plotters, DejaVu Sans via ab_glyph).

use std::path::Path;
use std::sync::OnceLock;

use anyhow::{anyhow, Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::results::{median, EpisodeResult, ExperimentResults, RunResult};

const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers DejaVu Sans as "sans-serif" once; plotters' ab_glyph backend has no system fonts.
fn ensure_font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var("TIMELESS_FONT")
            .ok()
            .or_else(|| FONT_PATHS.iter().find(|p| Path::new(p).exists()).map(|p| p.to_string()))
            .ok_or("no DejaVuSans.ttf found (install fonts-dejavu-core or set TIMELESS_FONT)")?;
        let bytes = std::fs::read(&path).map_err(|e| format!("reading {path}: {e}"))?;
        plotters::style::register_font("sans-serif", FontStyle::Normal, Box::leak(bytes.into_boxed_slice()))
            .map_err(|_| format!("{path} is not a usable font"))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

fn method_color(method: &str) -> RGBColor {
    match method {
        "ct" => RGBColor(31, 119, 180),
        "dt" => RGBColor(214, 39, 40),
        "dt-euler" => RGBColor(148, 103, 189),
        _ => RGBColor(44, 160, 44),
    }
}

fn method_label(method: &str) -> &'static str {
    match method {
        "ct" => "continuous time (CT)",
        "dt" => "discrete time, one-step model (DT)",
        "dt-euler" => "discrete time, Euler steps of CT's model (DT-Euler)",
        _ => "certainty equivalence (CE)",
    }
}

/// Which cost of an episode a panel shows.
type Metric = fn(&EpisodeResult) -> Option<f64>;

fn continuous_eval(e: &EpisodeResult) -> Option<f64> {
    Some(e.eval_cost)
}

fn zoh_eval(e: &EpisodeResult) -> Option<f64> {
    e.zoh_eval_cost
}

const Y_MIN: f64 = 0.95;
const Y_MAX: f64 = 20.0;

/// One panel: eval/J* per episode, median line and min–max band over seeds, per method.
/// One method's seeds per episode: the band between their least and greatest values (within
/// `range`) and the median line, labelled.
fn band_and_median<'a, CT>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
    per_episode: &[Vec<f64>],
    range: (f64, f64),
    color: RGBColor,
    method: &str,
) -> Result<()>
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    let lo: Vec<(f64, f64)> =
        per_episode.iter().enumerate().map(|(e, v)| (e as f64, v.iter().cloned().fold(range.1, f64::min))).collect();
    let hi: Vec<(f64, f64)> =
        per_episode.iter().enumerate().map(|(e, v)| (e as f64, v.iter().cloned().fold(range.0, f64::max))).collect();
    let band: Vec<(f64, f64)> = lo.iter().cloned().chain(hi.iter().rev().cloned()).collect();
    chart.draw_series(std::iter::once(Polygon::new(band, color.mix(0.18)))).map_err(|e| anyhow!("{e}"))?;
    let mid: Vec<(f64, f64)> =
        per_episode.iter().enumerate().map(|(e, v)| (e as f64, median(v.iter().cloned()))).collect();
    chart
        .draw_series(LineSeries::new(mid, color.stroke_width(2)))
        .map_err(|e| anyhow!("{e}"))?
        .label(method_label(method))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
    Ok(())
}

fn learning_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    title: &str,
    runs: &[&RunResult],
    metric: Metric,
) -> Result<()> {
    // An LQR run is judged against J*; any other plant against its reference cost.
    let lqr = runs.iter().all(|r| r.references.optimum.is_some());
    let episodes = runs.iter().map(|r| r.episodes.len()).max().unwrap_or(1);
    let observed = runs
        .iter()
        .flat_map(|r| r.episodes.iter().filter_map(move |e| metric(e).map(|c| c / r.reference())))
        .filter(|v| v.is_finite())
        .fold(1.1f64, f64::max);
    let y_max = (observed * 1.15).min(Y_MAX);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d(0f64..(episodes.max(2) - 1) as f64, (Y_MIN..y_max).log_scale())
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("episode")
        .y_desc(if lqr { "eval cost / J*" } else { "eval cost / reference" })
        .light_line_style(TRANSPARENT)
        .y_label_formatter(&|v| format!("{v:.2}"))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let clip = |v: f64| if v.is_finite() { v.clamp(Y_MIN, y_max) } else { y_max };
    let static_ratio = median(runs.iter().map(|r| r.references.static_optimum.unwrap_or(f64::NAN) / r.reference()));
    chart
        .draw_series(LineSeries::new([(0.0, 1.0), ((episodes - 1) as f64, 1.0)], BLACK.stroke_width(2)))
        .map_err(|e| anyhow!("{e}"))?
        .label(match (lqr, runs[0].setup.simulator.as_str()) {
            (true, _) => "Riccati optimum J*",
            (false, "pendulum-swingup" | "cartpole-swingup") => "reference: trained on the true dynamics",
            (false, _) => "reference: LQR gain of the linearisation",
        })
        .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], BLACK));
    if static_ratio.is_finite() {
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, clip(static_ratio)), ((episodes - 1) as f64, clip(static_ratio))],
                6,
                4,
                RGBColor(120, 120, 120).stroke_width(2),
            ))
            .map_err(|e| anyhow!("{e}"))?
            .label("best static gain")
            .legend(|(x, y)| PathElement::new([(x, y), (x + 16, y)], RGBColor(120, 120, 120)));
    }
    let mut methods: Vec<&str> = runs.iter().map(|r| r.setup.method.as_str()).collect();
    methods.sort();
    methods.dedup();
    for method in methods {
        let of_method: Vec<&&RunResult> = runs.iter().filter(|r| r.setup.method == method).collect();
        let color = method_color(method);
        if !of_method.iter().any(|r| r.episodes.iter().any(|e| metric(e).is_some())) {
            continue;
        }
        let per_episode: Vec<Vec<f64>> = (0..episodes)
            .map(|e| {
                of_method
                    .iter()
                    .filter_map(|r| r.episodes.get(e).and_then(|ep| metric(ep)).map(|c| clip(c / r.reference())))
                    .collect()
            })
            .collect();
        band_and_median(&mut chart, &per_episode, (Y_MIN, y_max), color, method)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

fn save_grid<F>(path: &Path, size: (u32, u32), rows: usize, cols: usize, mut panel: F) -> Result<()>
where
    F: FnMut(usize, usize, &DrawingArea<BitMapBackend, Shift>) -> Result<()>,
{
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let areas = root.split_evenly((rows, cols));
        for (i, area) in areas.iter().enumerate() {
            panel(i / cols, i % cols, area)?;
        }
        root.present().map_err(|e| anyhow!("{e}"))?;
    }
    write_png(path, size, &rgb).with_context(|| format!("writing {}", path.display()))
}

/// Encodes an RGB8 buffer with the `png` crate (plotters' own encoder would bring a second
/// `image` crate into the build).
fn write_png(path: &Path, (width, height): (u32, u32), rgb: &[u8]) -> Result<()> {
    let file = std::io::BufWriter::new(std::fs::File::create(path)?);
    let mut encoder = png::Encoder::new(file, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.write_header()?.write_image_data(rgb)?;
    Ok(())
}

/// Figure 1 (learning curves per dt) and Figure 2 (training time per episode vs dt).
fn exp1_figures(results: &ExperimentResults, out: &Path) -> Result<()> {
    let mut dts: Vec<f64> = results.runs.iter().map(|r| r.setup.dt).collect();
    dts.sort_by(f64::total_cmp);
    dts.dedup();
    save_grid(&out.join("fig1_exp1_learning.png"), (420 * dts.len() as u32, 400), 1, dts.len(), |_, c, area| {
        let runs: Vec<&RunResult> = results.runs.iter().filter(|r| r.setup.dt == dts[c]).collect();
        learning_panel(area, &format!("(8, 8), dt = {}", dts[c]), &runs, continuous_eval)
    })?;
    save_grid(
        &out.join("fig1b_exp1_learning_zoh_eval.png"),
        (420 * dts.len() as u32, 400),
        1,
        dts.len(),
        |_, c, area| {
            let runs: Vec<&RunResult> = results.runs.iter().filter(|r| r.setup.dt == dts[c]).collect();
            learning_panel(area, &format!("(8, 8), dt = {}, ZOH evaluation", dts[c]), &runs, zoh_eval)
        },
    )?;
    save_grid(&out.join("fig2_exp1_train_time.png"), (640, 440), 1, 1, |_, _, root| {
        train_time_panel(root, results, &dts)
    })
}

/// Figure 2's one panel: the median training time per episode against dt, per method.
fn train_time_panel(root: &DrawingArea<BitMapBackend, Shift>, results: &ExperimentResults, dts: &[f64]) -> Result<()> {
    let times: Vec<f64> = results.runs.iter().map(|r| r.mean_train_seconds()).filter(|t| *t > 0.0).collect();
    let (tmin, tmax) = times.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
    let (dmin, dmax) = (dts[0], dts[dts.len() - 1]);
    let mut chart = ChartBuilder::on(root)
        .caption("Training time per episode", ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(36)
        .y_label_area_size(60)
        .build_cartesian_2d((dmin * 0.8..dmax * 1.25).log_scale(), (tmin.max(1e-6) * 0.5..tmax * 2.0).log_scale())
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("dt")
        .y_desc("seconds (median over seeds)")
        .light_line_style(TRANSPARENT)
        .x_labels(6)
        .x_label_formatter(&|v| format!("{}", (v * 1000.0).round() / 1000.0))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let mut methods: Vec<&str> = results.runs.iter().map(|r| r.setup.method.as_str()).collect();
    methods.sort();
    methods.dedup();
    for method in methods {
        let color = method_color(method);
        let points: Vec<(f64, f64)> = dts
            .iter()
            .map(|&dt| {
                (
                    dt,
                    median(
                        results
                            .runs
                            .iter()
                            .filter(|r| r.setup.method == method && r.setup.dt == dt)
                            .map(|r| r.mean_train_seconds()),
                    ),
                )
            })
            .collect();
        chart
            .draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(method_label(method))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, color.filled()))).map_err(|e| anyhow!("{e}"))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// Figure 3: learning curves per (task size, interval setting).
fn exp2_figure(results: &ExperimentResults, out: &Path) -> Result<()> {
    let mut sizes: Vec<(usize, usize)> = results.runs.iter().map(|r| (r.setup.n, r.setup.m)).collect();
    sizes.sort();
    sizes.dedup();
    let mut settings: Vec<(String, f64)> =
        results.runs.iter().map(|r| (r.setup.intervals.clone(), r.setup.err)).collect();
    settings.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.total_cmp(&b.1)));
    settings.dedup();
    let (rows, cols) = (sizes.len(), settings.len());
    save_grid(
        &out.join("fig3_exp2_inconsistent.png"),
        (420 * cols as u32, 400 * rows as u32),
        rows,
        cols,
        |r, c, area| {
            let (n, m) = sizes[r];
            let (kind, err) = &settings[c];
            let runs: Vec<&RunResult> = results
                .runs
                .iter()
                .filter(|x| (x.setup.n, x.setup.m) == (n, m) && &x.setup.intervals == kind && x.setup.err == *err)
                .collect();
            let label = if kind == "exponential" { "exponential intervals".to_string() } else { format!("e = {err}") };
            learning_panel(area, &format!("({n}, {m}), {label}"), &runs, continuous_eval)
        },
    )
}

/// One panel per (plant, CT model): eval / reference per episode, every method.
fn plants_figure(results: &ExperimentResults, out: &Path) -> Result<()> {
    let mut panels: Vec<(String, String)> =
        results.runs.iter().map(|r| (r.setup.simulator.clone(), r.setup.model.clone())).collect();
    panels.sort();
    panels.dedup();
    save_grid(&out.join("fig_plants.png"), (460 * panels.len() as u32, 400), 1, panels.len(), |_, c, area| {
        let (plant, model) = &panels[c];
        // The affine panel shows every method; another model's panel shows CT with it.
        let runs: Vec<&RunResult> =
            results.runs.iter().filter(|r| &r.setup.simulator == plant && (&r.setup.model == model)).collect();
        learning_panel(area, &format!("{plant}, e = {}, {model} model", runs[0].setup.err), &runs, continuous_eval)
    })
}

/// The fraction of evaluation starts swung up per episode: median over seeds and the band of
/// all seeds, one line per method.
fn success_panel(area: &DrawingArea<BitMapBackend, Shift>, title: &str, runs: &[&RunResult]) -> Result<()> {
    let episodes = runs.iter().map(|r| r.episodes.len()).max().unwrap_or(1);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(48)
        .build_cartesian_2d(0f64..(episodes.max(2) - 1) as f64, -0.02f64..1.02)
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("episode")
        .y_desc("success rate (eval starts upright)")
        .light_line_style(TRANSPARENT)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    let mut methods: Vec<&str> = runs.iter().map(|r| r.setup.method.as_str()).collect();
    methods.sort();
    methods.dedup();
    for method in methods {
        let of_method: Vec<&&RunResult> = runs.iter().filter(|r| r.setup.method == method).collect();
        let color = method_color(method);
        let per_episode: Vec<Vec<f64>> = (0..episodes)
            .map(|e| of_method.iter().filter_map(|r| r.episodes.get(e).and_then(|ep| ep.success_rate)).collect())
            .collect();
        band_and_median(&mut chart, &per_episode, (0.0, 1.0), color, method)?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    Ok(())
}

/// The swing-up: per error rate e, the eval cost over the reference (top) and the success rate
/// (bottom) per episode, every method.
fn swingup_figure(results: &ExperimentResults, out: &Path) -> Result<()> {
    let mut errs: Vec<u64> = results.runs.iter().map(|r| (r.setup.err * 1000.0).round() as u64).collect();
    errs.sort();
    errs.dedup();
    save_grid(&out.join("fig_swingup.png"), (520 * errs.len() as u32, 800), 2, errs.len(), |row, c, area| {
        let runs: Vec<&RunResult> =
            results.runs.iter().filter(|r| (r.setup.err * 1000.0).round() as u64 == errs[c]).collect();
        let e = errs[c] as f64 / 1000.0;
        let task = if runs[0].setup.simulator.starts_with("cartpole") { "cart-pole" } else { "pendulum" };
        match row {
            0 => learning_panel(area, &format!("{task} swing-up, e = {e}"), &runs, continuous_eval),
            _ => success_panel(area, &format!("swung up, e = {e}"), &runs),
        }
    })
}

/// Draws the experiment's figures into `out`.
pub fn draw_all(results: &ExperimentResults, out: &Path) -> Result<()> {
    ensure_font()?;
    match results.experiment.as_str() {
        "exp1" => exp1_figures(results, out),
        e if e.starts_with("plants") => plants_figure(results, out),
        e if e.starts_with("swingup") => swingup_figure(results, out),
        _ => exp2_figure(results, out),
    }
}

/// One line of the latency figure: a label, its colour, dashed or not, and the loss (%) per latency.
pub struct LossLine {
    /// Legend label.
    pub label: String,
    /// The method's colour key (`ct`, `dt`).
    pub method: String,
    /// Dashed (compensated).
    pub dashed: bool,
    /// Median loss in % per latency distribution, in the order of the x axis.
    pub losses: Vec<f64>,
}

/// Experiment 3: the loss against zero latency, per latency distribution (by spread), one panel
/// per task size, one line per method and compensation.
pub fn latency_figure(panels: &[(String, Vec<LossLine>)], latencies: &[String], path: &Path) -> Result<()> {
    ensure_font()?;
    save_grid(path, (560 * panels.len() as u32, 420), 1, panels.len(), |_, c, area| {
        let (title, lines) = &panels[c];
        let top = lines.iter().flat_map(|l| l.losses.iter().copied()).filter(|v| v.is_finite()).fold(1.0f64, f64::max);
        let bottom =
            lines.iter().flat_map(|l| l.losses.iter().copied()).filter(|v| v.is_finite()).fold(0.0f64, f64::min);
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(36)
            .y_label_area_size(52)
            .build_cartesian_2d(-0.3f64..(latencies.len() as f64 - 0.7), (bottom * 1.1 - 0.1)..(top * 1.15))
            .map_err(|e| anyhow!("{e}"))?;
        let names = latencies.to_vec();
        chart
            .configure_mesh()
            .x_labels(latencies.len())
            .x_label_formatter(&|v| names.get(v.round() as usize).cloned().unwrap_or_default())
            .x_desc("latency distribution (100 Hz capture, FIFO)")
            .y_desc("cost vs zero latency (%)")
            .light_line_style(TRANSPARENT)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for line in lines {
            let color = method_color(&line.method);
            let points: Vec<(f64, f64)> = line.losses.iter().enumerate().map(|(i, v)| (i as f64, *v)).collect();
            let style = color.stroke_width(2);
            let series = if line.dashed {
                chart.draw_series(DashedLineSeries::new(points.clone(), 6, 4, style)).map_err(|e| anyhow!("{e}"))?
            } else {
                chart.draw_series(LineSeries::new(points.clone(), style)).map_err(|e| anyhow!("{e}"))?
            };
            let dashed = line.dashed;
            series.label(line.label.clone()).legend(move |(x, y)| {
                let style = color.stroke_width(2);
                let gap = if dashed { 6 } else { 0 };
                EmptyElement::at((x, y))
                    + PathElement::new([(0, 0), (5, 0)], style)
                    + PathElement::new([(5 + gap, 0), (16, 0)], style)
            });
            chart
                .draw_series(points.iter().map(|&(x, y)| Circle::new((x, y), 3, color.filled())))
                .map_err(|e| anyhow!("{e}"))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| anyhow!("{e}"))
    })
}
