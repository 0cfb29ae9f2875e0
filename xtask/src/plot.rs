//! The figures as SVG and PNG, drawn with plotters and the embedded DejaVu font (no
//! system font libraries needed).

use std::path::Path;
use std::sync::Once;

use experiments::fig3::{Fig3Config, Fig3Row};
use experiments::fig4::{Fig4Config, Fig4Row};
use experiments::fig4_methods::Fig4MethodsConfig;
use plotters::coord::Shift;
use plotters::prelude::*;

const SIZE: (u32, u32) = (900, 620);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A font the crate ships cannot be invalid; if it were, text would be missing.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// One curve: points `(x, mean, stderr)`.
struct Curve {
    label: String,
    color: RGBColor,
    points: Vec<(f64, f64, f64)>,
}

const COLORS: [RGBColor; 6] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
];

struct Axes<'a> {
    caption: &'a str,
    x_desc: &'a str,
    y_desc: &'a str,
    log_x: bool,
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, axes: &Axes, curves: &[Curve]) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("drawing: {e:?}");
    root.fill(&WHITE).map_err(e)?;
    let all = curves.iter().flat_map(|c| c.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, m, s) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(m - s);
        y1 = y1.max(m + s);
    }
    let pad = 0.05 * (y1 - y0).max(1e-9);
    let (y0, y1) = ((y0 - pad).min(0.0).max(if y0 >= 0.0 { 0.0 } else { f64::NEG_INFINITY }), y1 + pad);
    let mut builder = ChartBuilder::on(root);
    builder.caption(axes.caption, ("sans-serif", 22)).margin(18).x_label_area_size(48).y_label_area_size(72);
    macro_rules! finish {
        ($chart:expr) => {{
            let mut chart = $chart;
            chart
                .configure_mesh()
                .x_desc(axes.x_desc)
                .y_desc(axes.y_desc)
                .label_style(("sans-serif", 15))
                .axis_desc_style(("sans-serif", 17))
                .draw()
                .map_err(e)?;
            for curve in curves {
                let color = curve.color;
                chart
                    .draw_series(LineSeries::new(curve.points.iter().map(|&(x, m, _)| (x, m)), color.stroke_width(2)))
                    .map_err(e)?
                    .label(curve.label.as_str())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2)));
                chart
                    .draw_series(
                        curve
                            .points
                            .iter()
                            .map(|&(x, m, s)| ErrorBar::new_vertical(x, m - s, m, m + s, color.filled(), 6)),
                    )
                    .map_err(e)?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::LowerRight)
                .label_font(("sans-serif", 15))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }};
    }
    if axes.log_x {
        finish!(builder.build_cartesian_2d((x0..x1 * 1.05).log_scale(), y0..y1).map_err(e)?);
    } else {
        finish!(builder.build_cartesian_2d(x0..x1, y0..y1).map_err(e)?);
    }
    root.present().map_err(e)
}

/// Writes `DIR/NAME.svg` and `DIR/NAME.png`, each through a temporary file.
fn write_both(dir: &Path, name: &str, axes: &Axes, curves: &[Curve]) -> Result<(), String> {
    register_font();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw(&root, axes, curves)?;
    }
    apprentice::output::write_atomically(&dir.join(format!("{name}.svg")), svg.as_bytes())
        .map_err(|e| format!("{name}.svg: {e}"))?;
    let png = dir.join(format!("{name}.png"));
    apprentice::output::write_through(&png, |tmp| -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
        Ok(draw(&root, axes, curves)?)
    })
    .map_err(|e| format!("{}: {e}", png.display()))
}

/// One curve per name, from rows given as `(method, x, mean, stderr)`.
fn curves<'a>(names: &[&str], rows: impl Iterator<Item = (&'a str, f64, f64, f64)> + Clone) -> Vec<Curve> {
    names
        .iter()
        .zip(COLORS)
        .map(|(&method, color)| Curve {
            label: method.to_owned(),
            color,
            points: rows.clone().filter(|r| r.0 == method).map(|(_, x, m, s)| (x, m, s)).collect(),
        })
        .collect()
}

/// Figure 3: distance to the expert's feature expectations against iterations.
pub fn fig3(dir: &Path, rows: &[Fig3Row], config: &Fig3Config) -> Result<(), String> {
    let points = rows.iter().map(|r| (r.method.as_str(), r.iteration as f64, r.mean, r.stderr));
    let caption = format!("Figure 3: {}x{} gridworld, {} runs, mean and 1 s.e.", config.size, config.size, config.runs);
    let axes = Axes {
        caption: &caption,
        x_desc: "Number of iterations",
        y_desc: "Distance to expert's feature expectations, (1-gamma) ||mu_E - mu||_2",
        log_x: false,
    };
    write_both(dir, "fig3", &axes, &curves(&["max-margin", "projection"], points))
}

/// Figure 4: performance against the number of trajectories (log scale); the six
/// curves of the paper (the mixtures' values are in the CSV only).
pub fn fig4(dir: &Path, rows: &[Fig4Row], config: &Fig4Config) -> Result<(), String> {
    let points = rows.iter().map(|r| (r.method.as_str(), r.m as f64, r.mean, r.stderr));
    let caption =
        format!("Figure 4: {}x{} gridworld, {} instances, mean and 1 s.e.", config.size, config.size, config.instances);
    let axes = Axes {
        caption: &caption,
        x_desc: "Number of sampled expert trajectories m (log scale)",
        y_desc: "Performance, (1-gamma) w* . mu(pi)",
        log_x: true,
    };
    write_both(dir, "fig4", &axes, &curves(&experiments::fig4::METHODS[..6], points))
}

/// Figure 4 extended: the expert and the methods beyond the paper, same axes.
pub fn fig4_methods(dir: &Path, rows: &[Fig4Row], config: &Fig4MethodsConfig) -> Result<(), String> {
    let points = rows.iter().map(|r| (r.method.as_str(), r.m as f64, r.mean, r.stderr));
    let base = &config.base;
    let caption = format!(
        "Figure 4, other methods: {}x{} gridworld, {} instances, mean and 1 s.e.",
        base.size, base.size, base.instances
    );
    let axes = Axes {
        caption: &caption,
        x_desc: "Number of sampled expert trajectories m (log scale)",
        y_desc: "Performance, (1-gamma) w* . mu(pi)",
        log_x: true,
    };
    write_both(dir, "fig4-methods", &axes, &curves(&experiments::fig4_methods::METHODS, points))
}

/// A log-log plot of seconds against states (`cargo xtask scale`): one curve per
/// `(label, points)`, each with a dashed slope-1 reference line (linear growth) through
/// its smallest point, into `DIR/scale.svg` and `DIR/scale.png`.
pub fn scale(dir: &Path, caption: &str, curves: &[(&str, Vec<(f64, f64)>)]) -> Result<(), String> {
    fn draw_scale<DB: DrawingBackend>(
        root: &DrawingArea<DB, Shift>,
        caption: &str,
        curves: &[(&str, Vec<(f64, f64)>)],
    ) -> Result<(), String>
    where
        DB::ErrorType: 'static,
    {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| format!("drawing: {e:?}");
        root.fill(&WHITE).map_err(e)?;
        // Each reference: from the curve's smallest x to the largest x of the plot.
        let x_max = curves.iter().flat_map(|c| c.1.iter()).map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        let references: Vec<Vec<(f64, f64)>> = curves
            .iter()
            .map(|(_, points)| {
                points
                    .iter()
                    .copied()
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map_or_else(Vec::new, |(x, y)| vec![(x, y), (x_max, y * x_max / x)])
            })
            .collect();
        let all = curves.iter().flat_map(|c| c.1.iter()).chain(references.iter().flatten());
        let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for &(x, y) in all.filter(|p| p.0 > 0.0 && p.1 > 0.0) {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !(x0.is_finite() && y0.is_finite()) {
            return Err("scale plot: no positive points".to_owned());
        }
        let (x0, x1, y0, y1) = (x0 / 1.6, x1 * 1.6, y0 / 2.0, y1 * 2.0);
        let mut chart = ChartBuilder::on(root)
            .caption(caption, ("sans-serif", 22))
            .margin(18)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("States (log scale)")
            .y_desc("Seconds, whole process (log scale)")
            .x_label_formatter(&|&x| match x {
                x if x >= 1e6 => format!("{}M", x / 1e6),
                x if x >= 1e4 => format!("{}k", x / 1e3),
                x => format!("{x:.0}"),
            })
            .y_label_formatter(&|&y| {
                // Two significant digits at most, without binary noise (0.7, not 0.7000000000000001).
                let digits = (1 - y.log10().floor() as i32).max(0) as usize;
                let text = format!("{y:.digits$}");
                if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.').to_owned() } else { text }
            })
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()
            .map_err(e)?;
        for (i, ((label, points), (reference, color))) in curves.iter().zip(references.iter().zip(COLORS)).enumerate() {
            chart
                .draw_series(LineSeries::new(points.iter().copied(), color.stroke_width(2)))
                .map_err(e)?
                .label(*label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, 4, color.filled()))).map_err(e)?;
            let dashes = chart
                .draw_series(DashedLineSeries::new(reference.iter().copied(), 8, 5, color.stroke_width(1)))
                .map_err(e)?;
            if i + 1 == curves.len() {
                // One legend entry for all the references, after the curves.
                dashes.label("dashed: slope 1 (linear growth) through each curve's smallest point").legend(
                    move |(x, y)| {
                        plotters::element::DashedPathElement::new(
                            vec![(x, y), (x + 24, y)],
                            6,
                            3,
                            BLACK.stroke_width(1),
                        )
                    },
                );
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(e)?;
        root.present().map_err(e)
    }

    register_font();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        draw_scale(&root, caption, curves)?;
    }
    apprentice::output::write_atomically(&dir.join("scale.svg"), svg.as_bytes())
        .map_err(|e| format!("scale.svg: {e}"))?;
    let png = dir.join("scale.png");
    apprentice::output::write_through(&png, |tmp| -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(tmp, SIZE).into_drawing_area();
        Ok(draw_scale(&root, caption, curves)?)
    })
    .map_err(|e| format!("{}: {e}", png.display()))
}
