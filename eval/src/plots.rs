//! PNG figures: the paper's per-pose x per-joint MAE heat map and per-view bar charts.
//!
//! Drawn with plotters' bitmap backend; text is rendered by its pure-Rust `ab_glyph` path from a
//! TTF file (DejaVu Sans from Debian's `fonts-dejavu-core` by default), so no system font library
//! is needed at build or run time.

use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::evaluate::Reference;
use crate::metrics::JOINTS;
use crate::summary::Summary;
use crate::EvalError;

/// Where the font is looked for when none is given.
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
const FONT: &str = "sans-serif";

static FONT_LOADED: OnceLock<Result<(), String>> = OnceLock::new();

/// Registers the TTF at `path` as the charts' font (once per process; the first path wins).
pub fn load_font(path: &Path) -> Result<(), EvalError> {
    FONT_LOADED
        .get_or_init(|| {
            let bytes = std::fs::read(path).map_err(|e| format!("cannot read font {}: {e}", path.display()))?;
            // plotters keeps fonts for the whole process; leaking one file is the intended use.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font(FONT, FontStyle::Normal, bytes)
                .map_err(|_| format!("{} is not a TrueType/OpenType font", path.display()))
        })
        .clone()
        .map_err(EvalError::Plot)
}

/// Writes text labels (text, x, y, size in px; black) onto a tightly packed RGB8 image of
/// `width` x `height`, in the figures' font from `font` (e.g. the titles of `mimic render`'s
/// panels).
pub fn draw_labels(
    rgb: &mut [u8],
    width: u32,
    height: u32,
    font: &Path,
    labels: &[(String, i32, i32, u32)],
) -> Result<(), EvalError> {
    load_font(font)?;
    let root = BitMapBackend::with_buffer(rgb, (width, height)).into_drawing_area();
    for (text, x, y, size) in labels {
        root.draw(&Text::new(text.as_str(), (*x, *y), (FONT, *size as f64).into_font().color(&BLACK)))
            .map_err(plot_err)?;
    }
    root.present().map_err(plot_err)
}

fn plot_err<E: std::fmt::Display>(e: E) -> EvalError {
    EvalError::Plot(e.to_string())
}

fn short_name(j: mimic_common::ArmJoint) -> &'static str {
    match j.name() {
        "shoulder_pitch" => "sh. pitch",
        "shoulder_roll" => "sh. roll",
        "elbow_bend" => "elbow",
        "forearm_rotation" => "forearm rot.",
        "wrist_bend" => "wrist",
        other => other,
    }
}

fn ref_name(r: Reference) -> &'static str {
    match r {
        Reference::Truth => "true-joint angles",
        Reference::Table => "the paper's table",
    }
}

/// White (0) to dark red (`max`).
fn heat_color(v: f64, max: f64) -> RGBColor {
    let t = (v / max).clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    RGBColor(lerp(255.0, 165.0), lerp(255.0, 15.0), lerp(255.0, 21.0))
}

/// Per-pose x per-joint MAE heat map (the paper's figure), values printed in the cells.
pub fn heat_map(summary: &Summary, reference: Reference, path: &Path) -> Result<(), EvalError> {
    let rows = &summary.per_pose;
    let (cell_w, cell_h, left, top) = (130i32, 34i32, 90i32, 70i32);
    let width = (left + cell_w * JOINTS.len() as i32 + 30) as u32;
    let height = (top + cell_h * rows.len().max(1) as i32 + 30) as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let title = format!("MAE (deg) per pose and joint vs {} — method {}", ref_name(reference), summary.method);
    root.draw(&Text::new(title, (10, 10), (FONT, 18).into_font())).map_err(plot_err)?;
    let label = (FONT, 15).into_font();
    for (c, j) in JOINTS.iter().enumerate() {
        let x = left + c as i32 * cell_w + 8;
        root.draw(&Text::new(short_name(*j), (x, top - 24), label.clone())).map_err(plot_err)?;
    }
    let max = 90.0; // fixed scale so that figures of different methods compare by colour
    for (r, (name, g)) in rows.iter().enumerate() {
        let y = top + r as i32 * cell_h;
        root.draw(&Text::new(format!("pose {name}"), (10, y + 9), label.clone())).map_err(plot_err)?;
        for c in 0..JOINTS.len() {
            let x = left + c as i32 * cell_w;
            let v = g.mae(reference).mae_deg(c);
            let fill = v.map(|v| heat_color(v, max)).unwrap_or(RGBColor(200, 200, 200));
            root.draw(&Rectangle::new([(x, y), (x + cell_w - 2, y + cell_h - 2)], fill.filled())).map_err(plot_err)?;
            let text = v.map(|v| format!("{v:.1}")).unwrap_or_else(|| "–".into());
            let color = if v.unwrap_or(0.0) > max * 0.6 { WHITE } else { BLACK };
            root.draw(&Text::new(text, (x + cell_w / 2 - 18, y + 9), label.clone().color(&color))).map_err(plot_err)?;
        }
    }
    let y = top + cell_h * rows.len() as i32 + 8;
    root.draw(&Text::new(format!("colour: 0 (white) to >= {max} deg (dark red)"), (10, y), (FONT, 13).into_font()))
        .map_err(plot_err)?;
    root.present().map_err(plot_err)
}

const VIEW_COLORS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Grouped bars: per joint, one bar per body orientation.
pub fn per_view_bars(summary: &Summary, reference: Reference, path: &Path) -> Result<(), EvalError> {
    let views = &summary.per_view;
    let max = views
        .iter()
        .flat_map(|(_, g)| (0..JOINTS.len()).filter_map(move |k| g.mae(reference).mae_deg(k)))
        .fold(10.0f64, f64::max);
    let root = BitMapBackend::new(path, (900, 480)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("MAE per view vs {} — method {}", ref_name(reference), summary.method), (FONT, 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..JOINTS.len() as f64, 0.0..max * 1.15)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .y_desc("MAE (deg)")
        .x_labels(0)
        .label_style((FONT, 14))
        .draw()
        .map_err(plot_err)?;
    // Joint names under the middle of each joint's interval (the axis itself has no labels).
    for (k, j) in JOINTS.iter().enumerate() {
        let (px, py) = chart.backend_coord(&(k as f64 + 0.5, 0.0));
        root.draw(&Text::new(short_name(*j), (px - 35, py + 10), (FONT, 15).into_font())).map_err(plot_err)?;
    }
    // Within each joint's unit interval the views' bars sit side by side with a gap at each end.
    let bar_w = 0.8 / views.len().max(1) as f64;
    for (vi, (view, g)) in views.iter().enumerate() {
        let color = VIEW_COLORS[vi % VIEW_COLORS.len()];
        let bars: Vec<(f64, f64)> = (0..JOINTS.len())
            .filter_map(|k| g.mae(reference).mae_deg(k).map(|v| (k as f64 + 0.1 + bar_w * vi as f64, v)))
            .collect();
        chart
            .draw_series(
                bars.into_iter().map(move |(x, v)| Rectangle::new([(x, 0.0), (x + bar_w * 0.95, v)], color.filled())),
            )
            .map_err(plot_err)?
            .label(format!("view {view} deg"))
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 14, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FONT, 14))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)
}

/// Writes all figures into `dir`; returns their file names.
pub fn write_figures(summary: &Summary, dir: &Path, font: &Path) -> Result<Vec<String>, EvalError> {
    load_font(font)?;
    let mut names = Vec::new();
    for (r, tag) in [(Reference::Truth, "truth"), (Reference::Table, "table")] {
        if r == Reference::Table && summary.overall.vs_table.mae_deg(0).is_none() {
            continue; // dataset without table angles
        }
        for (kind, f) in [
            ("heatmap_per_pose", heat_map as fn(&Summary, Reference, &Path) -> Result<(), EvalError>),
            ("per_view", per_view_bars),
        ] {
            let name = format!("{kind}_vs_{tag}.png");
            let p: PathBuf = dir.join(&name);
            f(summary, r, &p)?;
            names.push(name);
        }
    }
    Ok(names)
}
