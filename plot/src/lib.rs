//! `columba plot`: the figures a reader of the paper expects, from a run directory (`columba sim
//! --out DIR`: `trajectory.csv`, `summary.json`, `scenario.toml`) or a compare directory
//! (`columba compare --out DIR`: `compare.json`).
//!
//! Run figures: `trajectories` (top view, obstacles, target and R_arrive, each UAV's path
//! coloured by its mode, E blue, H red, lost grey), `distance` (distance to the target over time,
//! every UAV and the mean), `order` (order parameter φ(t) = |Σv|/Σ|v|), `separation` (minimum 3-D
//! separation with r_collision). Compare figure: `compare` (clean and arrival rates per
//! controller). PNG through plotters' bitmap backend, or SVG.
//!
//! Text needs a TrueType font, read at run time (no fontconfig): `$COLUMBA_FONT`, else the first
//! of a few usual system paths (DejaVu Sans, Liberation Sans, Noto Sans).
use anyhow::{Context, Result, anyhow, bail};
use columba_model::geometry::Obstacle;
use columba_world::Scenario;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Output format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

impl Format {
    fn ext(self) -> &'static str {
        match self {
            Format::Png => "png",
            Format::Svg => "svg",
        }
    }
}

const SIZE: (u32, u32) = (1000, 720);
const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
    "/Library/Fonts/Arial.ttf",
];

/// Registers a TrueType font as plotters' "sans-serif" (once per process).
pub fn ensure_font() -> Result<()> {
    static DONE: std::sync::OnceLock<std::result::Result<(), String>> = std::sync::OnceLock::new();
    DONE.get_or_init(|| {
        let from_env = std::env::var("COLUMBA_FONT").ok();
        let candidates = from_env.iter().map(String::as_str).chain(FONT_PATHS.iter().copied());
        for p in candidates {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found for the figures' text: set COLUMBA_FONT to a .ttf file (tried {})",
            FONT_PATHS.join(", ")
        ))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// One row of `trajectory.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub tick: u64,
    pub t: f64,
    pub uav: usize,
    pub pos: [f64; 3],
    pub speed: f64,
    pub heading: f64,
    pub zdot: f64,
    pub mode_h: bool,
    pub informed: bool,
    pub lost: bool,
}

/// A run directory read back: samples grouped by tick, the scenario, the summary.
pub struct RunData {
    /// `ticks[k][i]` = UAV i at the k-th recorded tick.
    pub ticks: Vec<Vec<Sample>>,
    pub scenario: Scenario,
    pub summary: serde_json::Value,
}

/// Parses `trajectory.csv` (the columns of `columba sim --out`, found by name).
pub fn read_trajectory(text: &str) -> Result<Vec<Vec<Sample>>> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().context("empty trajectory.csv")?.split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).ok_or_else(|| anyhow!("no column `{name}`"));
    let c = [
        col("tick")?,
        col("t")?,
        col("uav")?,
        col("x")?,
        col("y")?,
        col("z")?,
        col("speed")?,
        col("heading")?,
        col("zdot")?,
        col("mode")?,
        col("informed")?,
        col("lost")?,
    ];
    let mut ticks: Vec<Vec<Sample>> = Vec::new();
    for (n, line) in lines.enumerate() {
        if line.is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let num = |k: usize| -> Result<f64> {
            f.get(c[k]).and_then(|v| v.parse().ok()).ok_or_else(|| anyhow!("trajectory.csv line {}: bad field", n + 2))
        };
        let s = Sample {
            tick: num(0)? as u64,
            t: num(1)?,
            uav: num(2)? as usize,
            pos: [num(3)?, num(4)?, num(5)?],
            speed: num(6)?,
            heading: num(7)?,
            zdot: num(8)?,
            mode_h: f.get(c[9]) == Some(&"H"),
            informed: num(10)? != 0.0,
            lost: num(11)? != 0.0,
        };
        if ticks.last().is_none_or(|v: &Vec<Sample>| v[0].tick != s.tick) {
            ticks.push(Vec::new());
        }
        ticks.last_mut().unwrap().push(s);
    }
    if ticks.is_empty() {
        bail!("trajectory.csv has no rows");
    }
    Ok(ticks)
}

/// Reads a run directory. The scenario is `scenario.toml` of the directory when there is one, else
/// the built-in named in `summary.json`.
pub fn read_run(dir: &Path) -> Result<RunData> {
    let csv = std::fs::read_to_string(dir.join("trajectory.csv"))
        .with_context(|| format!("{}: no trajectory.csv (written by `columba sim --out`)", dir.display()))?;
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("summary.json"))
            .with_context(|| format!("{}: no summary.json", dir.display()))?,
    )?;
    let file = dir.join("scenario.toml");
    let scenario = if file.exists() {
        columba_world::scenario::load(&file.to_string_lossy())?
    } else {
        let name = summary["scenario"].as_str().context("summary.json has no scenario")?;
        columba_world::scenario::load(name)?
    };
    Ok(RunData { ticks: read_trajectory(&csv)?, scenario, summary })
}

fn velocity(s: &Sample) -> [f64; 3] {
    [s.speed * s.heading.cos(), s.speed * s.heading.sin(), s.zdot]
}

/// Order parameter of one tick: |Σ v_i| / Σ |v_i| (docs/model.md §9).
pub fn order_parameter(tick: &[Sample]) -> f64 {
    let (mut sum, mut norm) = ([0.0; 3], 0.0);
    for s in tick {
        let v = velocity(s);
        for k in 0..3 {
            sum[k] += v[k];
        }
        norm += (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    }
    if norm > 0.0 { (sum[0] * sum[0] + sum[1] * sum[1] + sum[2] * sum[2]).sqrt() / norm } else { 1.0 }
}

/// Minimum 3-D distance between two UAVs at one tick.
pub fn min_separation(tick: &[Sample]) -> f64 {
    let mut m = f64::INFINITY;
    for (a, p) in tick.iter().enumerate() {
        for q in &tick[a + 1..] {
            let d = (0..3).map(|k| (p.pos[k] - q.pos[k]).powi(2)).sum::<f64>().sqrt();
            m = m.min(d);
        }
    }
    m
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e}")
}

/// Draws onto a PNG or SVG file.
fn with_area(
    path: &Path,
    format: Format,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> Result<()>,
    draw_svg: impl FnOnce(&DrawingArea<SVGBackend, Shift>) -> Result<()>,
) -> Result<()> {
    match format {
        Format::Png => {
            let root = BitMapBackend::new(path, SIZE).into_drawing_area();
            root.fill(&WHITE).map_err(err)?;
            draw(&root)?;
            root.present().map_err(err)
        }
        Format::Svg => {
            let root = SVGBackend::new(path, SIZE).into_drawing_area();
            root.fill(&WHITE).map_err(err)?;
            draw_svg(&root)?;
            root.present().map_err(err)
        }
    }
}

macro_rules! both {
    ($path:expr, $format:expr, |$root:ident| $body:block) => {
        with_area($path, $format, |$root| $body, |$root| $body)
    };
}

/// A line: points, colour, width.
type Series = (Vec<(f64, f64)>, RGBColor, u32);

const E_COLOUR: RGBColor = RGBColor(31, 119, 180);
const H_COLOUR: RGBColor = RGBColor(214, 39, 40);
const LOST_COLOUR: RGBColor = RGBColor(140, 140, 140);
const OBSTACLE_COLOUR: RGBColor = RGBColor(150, 150, 150);

fn title(d: &RunData, what: &str) -> String {
    let s = &d.summary;
    format!(
        "{} seed {} ({}): {}",
        s["scenario"].as_str().unwrap_or("?"),
        s["seed"].as_u64().unwrap_or(0),
        s["controller"].as_str().unwrap_or("?"),
        what
    )
}

fn obstacles(s: &Scenario) -> Vec<Obstacle> {
    let mut v: Vec<Obstacle> = s
        .cylinders
        .iter()
        .map(|c| Obstacle::Cylinder {
            center: columba_model::math::Vec2::new(c.x, c.y),
            radius: c.radius,
            height: c.height,
        })
        .collect();
    v.extend(s.boxes.iter().map(|b| Obstacle::Box { min: b.min.into(), max: b.max.into() }));
    v
}

fn circle(cx: f64, cy: f64, r: f64) -> Vec<(f64, f64)> {
    (0..=72).map(|k| k as f64 * std::f64::consts::TAU / 72.0).map(|a| (cx + r * a.cos(), cy + r * a.sin())).collect()
}

/// Top view: obstacles, target with R_arrive, every UAV's path coloured by mode.
fn draw_trajectories<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &RunData) -> Result<()> {
    let obs = obstacles(&d.scenario);
    let t = d.scenario.mission.target;
    let r_arrive = d.scenario.mission.r_arrive;
    let (mut x0, mut x1, mut y0, mut y1) = (t[0] - r_arrive, t[0] + r_arrive, t[1] - r_arrive, t[1] + r_arrive);
    for tick in &d.ticks {
        for s in tick {
            x0 = x0.min(s.pos[0]);
            x1 = x1.max(s.pos[0]);
            y0 = y0.min(s.pos[1]);
            y1 = y1.max(s.pos[1]);
        }
    }
    // Equal scales on both axes.
    let (w, h) = (SIZE.0 as f64 - 100.0, SIZE.1 as f64 - 110.0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let half_x = ((x1 - x0) / 2.0 + 30.0).max((y1 - y0) / 2.0 * w / h + 30.0);
    let half_y = half_x * h / w;
    let mut chart = ChartBuilder::on(root)
        .caption(title(d, "top view (E blue, H red, lost grey)"), ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(cx - half_x..cx + half_x, cy - half_y..cy + half_y)
        .map_err(err)?;
    chart.configure_mesh().x_desc("x (m, east)").y_desc("y (m, north)").draw().map_err(err)?;
    for o in &obs {
        let poly = match *o {
            Obstacle::Cylinder { center, radius, .. } => circle(center.x, center.y, radius),
            Obstacle::Box { min, max } => vec![(min.x, min.y), (max.x, min.y), (max.x, max.y), (min.x, max.y)],
        };
        chart.draw_series(std::iter::once(Polygon::new(poly, OBSTACLE_COLOUR.filled()))).map_err(err)?;
    }
    chart
        .draw_series(std::iter::once(PathElement::new(circle(t[0], t[1], r_arrive), BLACK.stroke_width(1))))
        .map_err(err)?;
    chart.draw_series(std::iter::once(Cross::new((t[0], t[1]), 8, BLACK.stroke_width(2)))).map_err(err)?;
    let n = d.ticks[0].len();
    for i in 0..n {
        // Runs of consecutive ticks in the same colour.
        let mut seg: Vec<(f64, f64)> = Vec::new();
        let mut colour: Option<RGBColor> = None;
        let width = if d.ticks[0][i].informed { 3 } else { 1 };
        for tick in &d.ticks {
            let Some(s) = tick.get(i) else { continue };
            let c = if s.lost {
                LOST_COLOUR
            } else if s.mode_h {
                H_COLOUR
            } else {
                E_COLOUR
            };
            if colour.is_some_and(|k| k != c) {
                let last = *seg.last().unwrap();
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        std::mem::take(&mut seg),
                        colour.unwrap().stroke_width(width),
                    )))
                    .map_err(err)?;
                seg.push(last);
            }
            colour = Some(c);
            seg.push((s.pos[0], s.pos[1]));
        }
        if let Some(c) = colour {
            chart.draw_series(std::iter::once(PathElement::new(seg, c.stroke_width(width)))).map_err(err)?;
        }
    }
    Ok(())
}

/// A time series figure: one line per series, optional horizontal reference line.
fn draw_series<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    series: &[Series],
    reference: Option<(f64, &str)>,
) -> Result<()> {
    let (mut t1, mut y0, mut y1) = (0.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for (s, _, _) in series {
        for &(t, y) in s {
            if y.is_finite() {
                t1 = t1.max(t);
                y0 = y0.min(y);
                y1 = y1.max(y);
            }
        }
    }
    if let Some((r, _)) = reference {
        y0 = y0.min(r);
        y1 = y1.max(r);
    }
    if !y0.is_finite() {
        (y0, y1) = (0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1.max(1e-3), (y0 - pad)..(y1 + pad))
        .map_err(err)?;
    chart.configure_mesh().x_desc("t (s)").y_desc(y_desc).draw().map_err(err)?;
    for (s, c, w) in series {
        chart.draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(*w))).map_err(err)?;
    }
    if let Some((r, label)) = reference {
        chart
            .draw_series(LineSeries::new([(0.0, r), (t1, r)], BLACK.stroke_width(1)))
            .map_err(err)?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
    }
    Ok(())
}

/// Writes the run figures into `out`; returns their paths.
pub fn plot_run(d: &RunData, out: &Path, format: Format) -> Result<Vec<PathBuf>> {
    ensure_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let path = |name: &str| out.join(format!("{name}.{}", format.ext()));
    let mut written = Vec::new();

    let p = path("trajectories");
    both!(&p, format, |root| { draw_trajectories(root, d) })?;
    written.push(p);

    let target = d.scenario.mission.target;
    let n = d.ticks[0].len();
    let dist = |s: &Sample| (0..3).map(|k| (s.pos[k] - target[k]).powi(2)).sum::<f64>().sqrt();
    let mut series: Vec<Series> = (0..n)
        .map(|i| {
            let pts = d.ticks.iter().filter_map(|tk| tk.get(i)).map(|s| (s.t, dist(s))).collect();
            let c = if d.ticks[0][i].informed { H_COLOUR } else { RGBColor(140, 180, 215) };
            (pts, c, 1)
        })
        .collect();
    let mean = d.ticks.iter().map(|tk| (tk[0].t, tk.iter().map(dist).sum::<f64>() / tk.len() as f64)).collect();
    series.push((mean, BLACK, 3));
    let p = path("distance");
    let cap = title(d, "distance to target (informed red, mean black)");
    both!(&p, format, |root| {
        draw_series(root, &cap, "distance to T (m)", &series, Some((d.scenario.mission.r_arrive, "R_arrive")))
    })?;
    written.push(p);

    let order: Vec<(f64, f64)> = d.ticks.iter().map(|tk| (tk[0].t, order_parameter(tk))).collect();
    let p = path("order");
    let cap = title(d, "order parameter |Σv|/Σ|v|");
    both!(&p, format, |root| { draw_series(root, &cap, "order parameter", &[(order.clone(), E_COLOUR, 2)], None) })?;
    written.push(p);

    let sep: Vec<(f64, f64)> = d.ticks.iter().map(|tk| (tk[0].t, min_separation(tk))).collect();
    let p = path("separation");
    let cap = title(d, "minimum separation");
    let r_col = d.scenario.params.r_collision;
    both!(&p, format, |root| {
        draw_series(root, &cap, "min separation (m)", &[(sep.clone(), E_COLOUR, 2)], Some((r_col, "r_collision")))
    })?;
    written.push(p);
    Ok(written)
}

/// One row of `compare.json` (the keys the bar chart needs).
#[derive(Debug, Clone, serde::Deserialize)]
pub struct CompareRow {
    pub controller: String,
    pub rules: String,
    pub scenario: String,
    pub runs: usize,
    pub clean_rate: f64,
    pub arrival_rate: f64,
}

fn draw_compare<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, rows: &[CompareRow]) -> Result<()> {
    let n = rows.len();
    let caption = format!(
        "{} ({} rules), {} seeds: clean (dark) and arrival (light) rate",
        rows[0].scenario, rows[0].rules, rows[0].runs
    );
    let names: Vec<String> = rows.iter().map(|r| r.controller.clone()).collect();
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..1.05)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n)
        .x_label_formatter(&|x| {
            let k = x.round();
            if (x - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
                names[k as usize].clone()
            } else {
                String::new()
            }
        })
        .y_desc("share of runs")
        .draw()
        .map_err(err)?;
    for (k, r) in rows.iter().enumerate() {
        let x = k as f64;
        chart
            .draw_series([
                Rectangle::new([(x - 0.38, 0.0), (x - 0.02, r.clean_rate)], E_COLOUR.filled()),
                Rectangle::new([(x + 0.02, 0.0), (x + 0.38, r.arrival_rate)], E_COLOUR.mix(0.4).filled()),
            ])
            .map_err(err)?;
    }
    Ok(())
}

/// Writes `compare.{png,svg}` from the rows of `compare.json`.
pub fn plot_compare(rows: &[CompareRow], out: &Path, format: Format) -> Result<Vec<PathBuf>> {
    if rows.is_empty() {
        bail!("compare.json has no rows");
    }
    ensure_font()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let p = out.join(format!("compare.{}", format.ext()));
    both!(&p, format, |root| { draw_compare(root, rows) })?;
    Ok(vec![p])
}

/// Plots a run directory or a compare directory (told apart by their files) into `out`.
pub fn plot_dir(dir: &Path, out: &Path, format: Format) -> Result<Vec<PathBuf>> {
    let compare = dir.join("compare.json");
    if compare.exists() {
        let rows: Vec<CompareRow> = serde_json::from_str(&std::fs::read_to_string(&compare)?)
            .with_context(|| format!("{}: not a compare.json", compare.display()))?;
        return plot_compare(&rows, out, format);
    }
    if dir.join("trajectory.csv").exists() {
        return plot_run(&read_run(dir)?, out, format);
    }
    bail!("{}: neither a run directory (trajectory.csv) nor a compare directory (compare.json)", dir.display())
}

#[cfg(test)]
mod tests {
    use super::*;

    const CSV: &str = "tick,t,uav,x,y,z,speed,heading,zdot,mode,informed,rank,lost,temp_active,temp_x,temp_y\n\
        0,0.00,0,0,0,100,10,0,0,E,1,1,0,0,0,0\n\
        0,0.00,1,3,4,100,10,0,0,H,0,2,0,0,0,0\n\
        1,0.10,0,1,0,100,10,0,0,E,1,1,0,0,0,0\n\
        1,0.10,1,4,4,100,10,3.14159265358979,0,H,0,2,0,0,0,0\n";

    #[test]
    fn csv_order_and_separation() {
        let t = read_trajectory(CSV).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t[0].len(), 2);
        assert!(t[0][1].mode_h && !t[0][0].mode_h);
        assert!((min_separation(&t[0]) - 5.0).abs() < 1e-12);
        assert!((order_parameter(&t[0]) - 1.0).abs() < 1e-12);
        assert!(order_parameter(&t[1]) < 1e-9, "opposite headings");
    }
}
