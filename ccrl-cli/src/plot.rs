//! Draws learning curves: one row of panels, each with labelled series,
//! optional translucent min-max bands and an optional dashed reference line
//! (e.g. the success threshold `1 - delta`), written to both PNG and SVG.
//!
//! The DejaVu Sans font is embedded and registered with plotters' `ab_glyph`
//! text renderer, so rendering needs neither fontconfig nor any system font.

use std::fmt::Display;
use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::register_font;

/// Embedded so the binary renders identical text on every machine, including
/// headless CI boxes without fonts installed.
static FONT_BYTES: &[u8] = include_bytes!(concat!(env!("CARGO_MANIFEST_DIR"), "/../assets/DejaVuSans.ttf"));

/// The family name plotters looks up for every text element we create; it is
/// also what the SVG output asks the viewer for, which is a sensible fallback.
const FONT_FAMILY: &str = "sans-serif";

/// Height of the figure; width grows with the number of panels.
const FIGURE_HEIGHT: u32 = 450;
/// Width given to each panel, so two panels make the requested ~1200x450.
const PANEL_WIDTH: u32 = 600;
/// Caps the bitmap allocation (width * height * 3 bytes) for absurd panel
/// counts; beyond it panels simply get narrower.
const MAX_FIGURE_WIDTH: u32 = 6000;

/// Values beyond this magnitude are skipped like NaN: spans and paddings of
/// larger values overflow to infinity, which breaks plotters' linear mapping.
const MAX_ABS: f64 = 1e300;
/// Smallest axis span we hand to plotters. Its tick search emits a single
/// tick for spans below `f64::EPSILON`, and would loop forever once repeated
/// division of the span underflows to zero; data varying by less than this
/// is drawn as flat.
const MIN_SPAN: f64 = 1e-12;
/// Relative variation below which data counts as constant; finer ticks than
/// this would be below f64 resolution and print as identical labels.
const CONSTANT_RELATIVE_SPAN: f64 = 1e-9;

/// matplotlib's "tab10": distinguishable, familiar, readable on white.
const PALETTE: [RGBColor; 10] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0xe3, 0x77, 0xc2),
    RGBColor(0x7f, 0x7f, 0x7f),
    RGBColor(0xbc, 0xbd, 0x22),
    RGBColor(0x17, 0xbe, 0xcf),
];

/// Black is not in the palette, so the reference line never collides with a
/// series colour.
const REFERENCE_COLOUR: RGBColor = RGBColor(0, 0, 0);

/// One curve of a panel.
///
/// Points are taken pairwise from `x` and `y` (the longer slice is truncated).
/// Points with a non-finite coordinate break the line into separate pieces
/// instead of being drawn; isolated finite points are drawn as dots.
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend text; an empty label keeps the curve out of the legend.
    pub label: &'a str,
    /// Horizontal coordinates, e.g. training episodes.
    pub x: &'a [f64],
    /// Vertical coordinates, e.g. estimated success probability.
    pub y: &'a [f64],
}

/// Optional min-max band around a series (same x as the series), drawn translucent.
///
/// The band takes the colour of the series with the same label, or failing
/// that the colour of the series at the same index in the panel.
#[derive(Debug, Clone, Copy)]
pub struct Band<'a> {
    /// Legend text; an empty label keeps the band out of the legend.
    pub label: &'a str,
    /// Horizontal coordinates shared with the series the band surrounds.
    pub x: &'a [f64],
    /// Lower edge of the band at each `x`.
    pub low: &'a [f64],
    /// Upper edge of the band at each `x`.
    pub high: &'a [f64],
}

/// One panel: title, y-axis label, series, optional bands, optional horizontal reference line (value, label) e.g. the threshold 1 - delta drawn dashed or in a distinct colour.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Title drawn above the panel; empty for none.
    pub title: &'a str,
    /// Description of the horizontal axis.
    pub x_label: &'a str,
    /// Description of the vertical axis.
    pub y_label: &'a str,
    /// Curves, coloured in order from a fixed palette, dashed past its
    /// ten colours.
    pub series: Vec<Series<'a>>,
    /// Translucent bands, drawn beneath all curves.
    pub bands: Vec<Band<'a>>,
    /// Horizontal reference line `(value, label)`, drawn dashed in black
    /// across the whole panel; a non-finite value is ignored.
    pub reference: Option<(f64, &'a str)>,
}

/// Failure to render or write one of the output files.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Rendering or writing the file at `path` failed.
    #[error("cannot draw {path}: {message}")]
    Draw {
        /// The output file being produced when the failure happened.
        path: String,
        /// The underlying plotters / I/O error, formatted.
        message: String,
    },
}

/// Draws panels side by side (one row, panels.len() columns) into both a PNG and an SVG file with the given overall caption. Size about 1200x450 per row for two panels.
///
/// Each panel gets 600x450 pixels (the total width is capped at 6000). The
/// PNG encoder chooses the format from the file extension, so `png` should
/// end in `.png`. An empty `panels` slice yields a figure with just the
/// caption. Parent directories are not created.
pub fn draw_panels(panels: &[Panel<'_>], caption: &str, png: &Path, svg: &Path) -> Result<(), PlotError> {
    ensure_font().map_err(|message| draw_error(png, message))?;
    let size = figure_size(panels.len());
    // Each backend is dropped at the end of its statement; the PNG is fully
    // written before the SVG starts so a failure names the right file.
    render(BitMapBackend::new(png, size).into_drawing_area(), panels, caption).map_err(|e| draw_error(png, e))?;
    render(SVGBackend::new(svg, size).into_drawing_area(), panels, caption).map_err(|e| draw_error(svg, e))?;
    Ok(())
}

fn draw_error(path: &Path, message: impl Display) -> PlotError {
    PlotError::Draw { path: path.display().to_string(), message: message.to_string() }
}

/// Registers the embedded font exactly once per process; plotters keeps a
/// global font table, and re-registering on every call would only churn it.
fn ensure_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES)
                .map_err(|_| "the embedded DejaVuSans.ttf could not be parsed".to_string())
        })
        .clone()
}

fn figure_size(panel_count: usize) -> (u32, u32) {
    let count = u32::try_from(panel_count.max(1)).unwrap_or(u32::MAX);
    (count.saturating_mul(PANEL_WIDTH).min(MAX_FIGURE_WIDTH), FIGURE_HEIGHT)
}

fn render<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    panels: &[Panel<'_>],
    caption: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    root.fill(&WHITE)?;
    let body = if caption.trim().is_empty() { root.clone() } else { root.titled(caption, (FONT_FAMILY, 26))? };
    // split_evenly divides by the column count, so zero panels must skip it.
    if !panels.is_empty() {
        for (area, panel) in body.split_evenly((1, panels.len())).iter().zip(panels) {
            draw_panel(area, panel)?;
        }
    }
    // Explicit, because the backends' Drop would swallow a write error.
    root.present()
}

type Point = (f64, f64);

/// A contiguous run of band samples: (x, low, high).
type BandRun = Vec<(f64, f64, f64)>;

fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS
}

/// Splits a curve at unusable samples so a NaN shows as a gap rather than a
/// jump to some arbitrary pixel.
fn line_runs(x: &[f64], y: &[f64]) -> Vec<Vec<Point>> {
    let mut runs = Vec::new();
    let mut current = Vec::new();
    for (&px, &py) in x.iter().zip(y) {
        if usable(px) && usable(py) {
            current.push((px, py));
        } else if !current.is_empty() {
            runs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

fn band_runs(band: &Band<'_>) -> Vec<BandRun> {
    let mut runs = Vec::new();
    let mut current = Vec::new();
    for ((&x, &low), &high) in band.x.iter().zip(band.low).zip(band.high) {
        if usable(x) && usable(low) && usable(high) {
            current.push((x, low, high));
        } else if !current.is_empty() {
            runs.push(std::mem::take(&mut current));
        }
    }
    if !current.is_empty() {
        runs.push(current);
    }
    runs
}

/// Outline of a band run: along the upper edge, then back along the lower.
fn band_outline(run: &[(f64, f64, f64)]) -> Vec<Point> {
    run.iter().map(|&(x, _, high)| (x, high)).chain(run.iter().rev().map(|&(x, low, _)| (x, low))).collect()
}

/// Axis range covering all values with ~5% padding, never empty or inverted,
/// and never so narrow or wide that plotters' tick search misbehaves.
fn padded_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| usable(*v))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let magnitude = lo.abs().max(hi.abs());
    let span = hi - lo;
    let (lo, hi) = if span <= magnitude * CONSTANT_RELATIVE_SPAN {
        let centre = lo / 2.0 + hi / 2.0;
        let half = if centre == 0.0 { 1.0 } else { centre.abs() * 0.1 };
        (centre - half, centre + half)
    } else {
        let pad = span * 0.05;
        (lo - pad, hi + pad)
    };
    if hi - lo < MIN_SPAN {
        let centre = lo / 2.0 + hi / 2.0;
        (centre - MIN_SPAN / 2.0, centre + MIN_SPAN / 2.0)
    } else {
        (lo, hi)
    }
}

/// Tick label formatter whose precision follows the axis span: plotters'
/// default prints neither tiny values (as "0.0") nor float noise well.
fn tick_formatter((lo, hi): (f64, f64)) -> impl Fn(&f64) -> String {
    let magnitude = lo.abs().max(hi.abs());
    // Ticks fall on 1/2/5 multiples of roughly a tenth of the span, so one
    // digit below that step's order of magnitude suffices.
    let step_exponent = ((hi - lo) / 10.0).log10().floor();
    let scientific = !(1e-3..1e6).contains(&magnitude);
    let decimals = if scientific {
        (magnitude.log10().floor() - step_exponent + 1.0).clamp(0.0, 8.0) as usize
    } else {
        (1.0 - step_exponent).clamp(0.0, 10.0) as usize
    };
    move |v: &f64| {
        if *v == 0.0 {
            return "0".to_string();
        }
        if scientific {
            let text = format!("{:.*e}", decimals, v);
            match text.split_once('e') {
                Some((mantissa, exponent)) => format!("{}e{}", trim_zeros(mantissa), exponent),
                None => text,
            }
        } else {
            let text = trim_zeros(&format!("{:.*}", decimals, v)).to_string();
            if text == "-0" {
                "0".to_string()
            } else {
                text
            }
        }
    }
}

fn trim_zeros(text: &str) -> &str {
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.')
    } else {
        text
    }
}

/// Picks the plot corner with the fewest data points for the legend, because
/// learning curves rise or fall and any fixed corner hides some of them.
fn legend_position(points: &[Point], x: (f64, f64), y: (f64, f64)) -> SeriesLabelPosition {
    // Rough footprint of a legend box, as a fraction of the plotting area.
    const REACH_X: f64 = 0.45;
    const REACH_Y: f64 = 0.4;
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let fraction = |v: f64, (lo, hi): (f64, f64)| (v - lo) / (hi - lo);
    let mut best = (SeriesLabelPosition::UpperRight, usize::MAX);
    for (position, right, upper) in corners {
        let count = points
            .iter()
            .filter(|&&(px, py)| {
                let fx = fraction(px, x);
                let fy = fraction(py, y);
                let in_x = if right { fx >= 1.0 - REACH_X } else { fx <= REACH_X };
                let in_y = if upper { fy >= 1.0 - REACH_Y } else { fy <= REACH_Y };
                in_x && in_y
            })
            .count();
        // Strictly fewer, so ties keep the conventional upper-right corner.
        if count < best.1 {
            best = (position, count);
        }
    }
    best.0
}

fn band_colour(panel: &Panel<'_>, band: &Band<'_>, index: usize) -> RGBColor {
    let matching = panel.series.iter().position(|s| !band.label.is_empty() && s.label == band.label);
    PALETTE[matching.unwrap_or(index) % PALETTE.len()]
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel<'_>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let series_runs: Vec<Vec<Vec<Point>>> = panel.series.iter().map(|s| line_runs(s.x, s.y)).collect();
    let band_runs: Vec<Vec<BandRun>> = panel.bands.iter().map(band_runs).collect();
    let reference = panel.reference.filter(|(value, _)| usable(*value));

    let line_points = series_runs.iter().flatten().flatten().copied();
    let band_samples = band_runs.iter().flatten().flatten().copied();
    let x_range = padded_range(line_points.clone().map(|(x, _)| x).chain(band_samples.clone().map(|(x, _, _)| x)));
    let y_range = padded_range(
        line_points
            .clone()
            .map(|(_, y)| y)
            .chain(band_samples.clone().flat_map(|(_, low, high)| [low, high]))
            .chain(reference.map(|(value, _)| value)),
    );

    let mut builder = ChartBuilder::on(area);
    builder.margin(12).margin_right(30).x_label_area_size(48).y_label_area_size(70);
    if !panel.title.trim().is_empty() {
        builder.caption(panel.title, (FONT_FAMILY, 20));
    }
    let mut chart = builder.build_cartesian_2d(x_range.0..x_range.1, y_range.0..y_range.1)?;

    let x_format = tick_formatter(x_range);
    let y_format = tick_formatter(y_range);
    chart
        .configure_mesh()
        .x_desc(panel.x_label)
        .y_desc(panel.y_label)
        .x_label_formatter(&x_format)
        .y_label_formatter(&y_format)
        .label_style((FONT_FAMILY, 13))
        .axis_desc_style((FONT_FAMILY, 15))
        .bold_line_style(RGBColor(0xdd, 0xdd, 0xdd))
        .light_line_style(RGBColor(0xf2, 0xf2, 0xf2))
        .draw()?;

    let mut legend_entries = 0usize;

    // Bands first so every curve stays visible on top of the shading.
    for (index, (band, runs)) in panel.bands.iter().zip(&band_runs).enumerate() {
        let fill = band_colour(panel, band, index).mix(0.22).filled();
        let drawn = chart.draw_series(runs.iter().map(|run| Polygon::new(band_outline(run), fill)))?;
        if !band.label.is_empty() {
            legend_entries += 1;
            drawn.label(band.label).legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 22, y + 6)], fill));
        }
    }

    for (index, (series, runs)) in panel.series.iter().zip(&series_runs).enumerate() {
        let colour = PALETTE[index % PALETTE.len()];
        let stroke = colour.stroke_width(2);
        // Past the palette's ten colours the curves are dashed, so that no
        // two series look alike.
        let dashed = index >= PALETTE.len();
        let paths = runs.iter().filter(|run| run.len() > 1);
        let drawn = if dashed {
            chart.draw_series(paths.map(|run| DashedPathElement::new(run.clone(), 8, 5, stroke)))?
        } else {
            chart.draw_series(paths.map(|run| PathElement::new(run.clone(), stroke)))?
        };
        if !series.label.is_empty() {
            legend_entries += 1;
            let drawn = drawn.label(series.label);
            if dashed {
                drawn.legend(move |(x, y)| DashedPathElement::new([(x, y), (x + 22, y)], 6, 4, stroke));
            } else {
                drawn.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], stroke));
            }
        }
        // A one-point path has no length and would vanish, so mark it.
        chart
            .draw_series(runs.iter().filter(|run| run.len() == 1).map(|run| Circle::new(run[0], 3, colour.filled())))?;
    }

    if let Some((value, label)) = reference {
        let stroke = REFERENCE_COLOUR.stroke_width(2);
        let drawn =
            chart.draw_series(DashedLineSeries::new([(x_range.0, value), (x_range.1, value)], 10, 6, stroke))?;
        if !label.is_empty() {
            legend_entries += 1;
            drawn.label(label).legend(move |(x, y)| DashedPathElement::new([(x, y), (x + 22, y)], 6, 4, stroke));
        }
    }

    // plotters draws an empty box when nothing is labelled; skip it instead.
    if legend_entries > 0 {
        let mut occupied: Vec<Point> = line_points.collect();
        occupied.extend(band_samples.flat_map(|(x, low, high)| [(x, low), (x, high)]));
        if let Some((value, _)) = reference {
            // The line crosses the full width, so sample it across the panel.
            occupied.extend((0..=20).map(|i| (x_range.0 + (x_range.1 - x_range.0) * f64::from(i) / 20.0, value)));
        }
        chart
            .configure_series_labels()
            .position(legend_position(&occupied, x_range, y_range))
            .margin(8)
            .legend_area_size(30)
            .label_font((FONT_FAMILY, 13))
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(0x99, 0x99, 0x99))
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Per-test directory: tests run in parallel and must not share files.
    fn scratch_dir(name: &str) -> PathBuf {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let unique = format!("ccrl-plot-{}-{}-{}", name, std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed));
        let dir = std::env::temp_dir().join(unique);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        dir
    }

    fn assert_outputs(png: &Path, svg: &Path) {
        let png_bytes = std::fs::read(png).expect("png written");
        assert!(png_bytes.starts_with(&[0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a]));
        let svg_text = std::fs::read_to_string(svg).expect("svg written");
        assert!(svg_text.contains("<svg"));
    }

    #[test]
    fn draws_two_panels_to_png_and_svg() {
        let dir = scratch_dir("two-panels");
        let x: Vec<f64> = (0..50).map(|i| f64::from(i) * 100.0).collect();
        let mean: Vec<f64> = x.iter().map(|v| 1.0 - (-v / 1500.0).exp()).collect();
        let low: Vec<f64> = mean.iter().map(|m| (m - 0.08).max(0.0)).collect();
        let high: Vec<f64> = mean.iter().map(|m| (m + 0.05).min(1.0)).collect();
        let baseline: Vec<f64> = x.iter().map(|v| 0.6 * (1.0 - (-v / 3000.0).exp())).collect();
        let loss: Vec<f64> = x.iter().map(|v| 5.0 * (-v / 1000.0).exp() + 0.1).collect();

        let panels = [
            Panel {
                title: "Success probability",
                x_label: "episode",
                y_label: "P(success)",
                series: vec![
                    Series { label: "ours", x: &x, y: &mean },
                    Series { label: "baseline", x: &x, y: &baseline },
                ],
                bands: vec![Band { label: "ours (min-max)", x: &x, low: &low, high: &high }],
                reference: Some((0.95, "1 - delta")),
            },
            Panel {
                title: "Loss",
                x_label: "episode",
                y_label: "loss",
                series: vec![Series { label: "loss", x: &x, y: &loss }],
                bands: vec![],
                reference: None,
            },
        ];
        let png = dir.join("curves.png");
        let svg = dir.join("curves.svg");
        draw_panels(&panels, "Learning curves", &png, &svg).expect("drawing succeeds");
        assert_outputs(&png, &svg);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn series_past_the_palette_are_dashed() {
        let dir = scratch_dir("eleven");
        let x: Vec<f64> = (0..40).map(f64::from).collect();
        let ys: Vec<Vec<f64>> = (0..11).map(|k| x.iter().map(|v| v * 0.1 + f64::from(k)).collect()).collect();
        let labels: Vec<String> = (0..11).map(|k| format!("s{k}")).collect();
        let panels = [Panel {
            title: "eleven",
            x_label: "x",
            y_label: "y",
            series: ys.iter().zip(&labels).map(|(y, l)| Series { label: l, x: &x, y }).collect(),
            bands: vec![],
            reference: None,
        }];
        let (png, svg) = (dir.join("eleven.png"), dir.join("eleven.svg"));
        draw_panels(&panels, "", &png, &svg).expect("drawing succeeds");
        let text = std::fs::read_to_string(&svg).expect("svg written");
        // The first and the eleventh series share the first colour: one
        // solid line and a legend stroke for the first, many dashes for the
        // eleventh. The second colour, used once, draws two paths.
        let count = |colour: &str| text.lines().filter(|l| l.contains(colour)).count();
        assert_eq!(count("#FF7F0E"), 2, "{text}");
        assert!(count("#1F77B4") > 10, "{}", count("#1F77B4"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn empty_series_do_not_panic() {
        let dir = scratch_dir("empty");
        let empty: [f64; 0] = [];
        let panels = [Panel {
            title: "",
            x_label: "",
            y_label: "",
            series: vec![Series { label: "nothing", x: &empty, y: &empty }],
            bands: vec![Band { label: "", x: &empty, low: &empty, high: &empty }],
            reference: None,
        }];
        let png = dir.join("empty.png");
        let svg = dir.join("empty.svg");
        draw_panels(&panels, "", &png, &svg).expect("empty series still render");
        assert_outputs(&png, &svg);
        draw_panels(&[], "no panels", &png, &svg).expect("no panels still render");
        assert_outputs(&png, &svg);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn degenerate_values_do_not_panic() {
        let dir = scratch_dir("degenerate");
        let nan = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        let single_x = [3.0];
        let single_y = [0.5];
        let gappy_x = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let gappy_y = [0.1, f64::NAN, 0.3, 0.4, f64::INFINITY, 0.6];
        let constant = [2.0; 6];
        let huge = [-1e308, 1e308, 1e299, -1e299];
        let tiny = [1e-320, 2e-320, 5e-324, 0.0];
        let near = [1e15, 1e15 + 1.0, 1e15 + 2.0, 1e15];
        let panels = [
            Panel {
                title: "nan",
                x_label: "x",
                y_label: "y",
                series: vec![Series { label: "nan", x: &nan, y: &nan }],
                bands: vec![Band { label: "nan band", x: &nan, low: &nan, high: &nan }],
                reference: Some((f64::NAN, "nan ref")),
            },
            Panel {
                title: "single",
                x_label: "x",
                y_label: "y",
                series: vec![Series { label: "one", x: &single_x, y: &single_y }],
                bands: vec![],
                reference: Some((0.5, "same as point")),
            },
            Panel {
                title: "gaps and constants",
                x_label: "x",
                y_label: "y",
                series: vec![
                    Series { label: "gappy", x: &gappy_x, y: &gappy_y },
                    Series { label: "constant", x: &gappy_x, y: &constant },
                    Series { label: "mismatched", x: &gappy_x, y: &single_y },
                ],
                bands: vec![Band { label: "c", x: &gappy_x, low: &gappy_y, high: &constant }],
                reference: Some((f64::INFINITY, "inf ref")),
            },
            Panel {
                title: "extremes",
                x_label: "x",
                y_label: "y",
                series: vec![
                    Series { label: "huge", x: &huge, y: &huge },
                    Series { label: "tiny", x: &tiny, y: &tiny },
                ],
                bands: vec![],
                reference: None,
            },
            Panel {
                title: "tiny only",
                x_label: "x",
                y_label: "y",
                series: vec![Series { label: "tiny", x: &tiny, y: &tiny }],
                bands: vec![],
                reference: None,
            },
            Panel {
                title: "near-constant large",
                x_label: "x",
                y_label: "y",
                series: vec![Series { label: "near", x: &near, y: &near }],
                bands: vec![],
                reference: Some((1e15, "")),
            },
        ];
        let png = dir.join("degenerate.png");
        let svg = dir.join("degenerate.svg");
        draw_panels(&panels, "degenerate", &png, &svg).expect("degenerate data renders");
        assert_outputs(&png, &svg);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn unwritable_path_is_a_typed_error() {
        let dir = scratch_dir("missing");
        let png = dir.join("no-such-dir").join("a.png");
        let svg = dir.join("no-such-dir").join("a.svg");
        let panels = [Panel { title: "t", x_label: "x", y_label: "y", series: vec![], bands: vec![], reference: None }];
        match draw_panels(&panels, "c", &png, &svg) {
            Err(PlotError::Draw { path, .. }) => assert!(path.ends_with("a.png")),
            Ok(()) => panic!("writing into a missing directory should fail"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn padded_range_is_nonempty_and_padded() {
        assert_eq!(padded_range([]), (0.0, 1.0));
        let (lo, hi) = padded_range([0.0, 10.0]);
        assert!((lo + 0.5).abs() < 1e-12 && (hi - 10.5).abs() < 1e-12);
        let (lo, hi) = padded_range([3.0, 3.0, f64::NAN]);
        assert!(lo < 3.0 && hi > 3.0);
        let (lo, hi) = padded_range([0.0]);
        assert!(lo < 0.0 && hi > 0.0);
        let (lo, hi) = padded_range([5e-324]);
        assert!(hi - lo >= MIN_SPAN);
    }

    #[test]
    fn tick_labels_are_compact() {
        let f = tick_formatter((0.0, 1.0));
        assert_eq!(f(&0.30000000000000004), "0.3");
        assert_eq!(f(&1.0), "1");
        let f = tick_formatter((0.0, 5000.0));
        assert_eq!(f(&2500.0), "2500");
        let f = tick_formatter((0.0, 2e-5));
        assert_eq!(f(&1e-5), "1e-5");
    }
}
