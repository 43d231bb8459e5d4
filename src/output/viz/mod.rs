//! Plots, with plotters: line charts with mean +- std bands and significance marks, and grouped
//! bar charts with error bars, each as SVG and as PNG.
//!
//! The PNG is drawn with the embedded DejaVu Sans (`src/viz/DejaVuSans.ttf`, its licence next to
//! it), so a fresh machine renders the same pixels. The SVG names the family "DejaVu Sans"
//! (falling back to sans-serif); the HTML report embeds the font once for all its inline SVGs
//! ([`font_face_css`]).

pub mod rrd;
pub mod scene;

use plotters::coord::Shift;
use plotters::prelude::*;

/// The embedded font.
pub static FONT_TTF: &[u8] = include_bytes!("DejaVuSans.ttf");
/// The family name plots use.
pub const FONT_FAMILY: &str = "DejaVu Sans";

/// Width and height of every plot, in pixels.
pub const SIZE: (u32, u32) = (900, 540);

#[derive(Debug, thiserror::Error)]
pub enum VizError {
    #[error("plot {title:?}: {reason}")]
    Draw { title: String, reason: String },
}

/// One line of a [`LineChart`].
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    /// (x, y), in x order.
    pub points: Vec<(f64, f64)>,
    /// (x, low, high): a shaded band, typically mean +- std over seeds.
    pub band: Vec<(f64, f64, f64)>,
    /// x positions to mark with a star (significant against the reference).
    pub marks: Vec<f64>,
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>) -> Series {
        Series {
            name: name.into(),
            points,
            band: Vec::new(),
            marks: Vec::new(),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct LineChart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    /// Fixed y range (success rates: 0..1); otherwise fitted to the data.
    pub y_range: Option<(f64, f64)>,
    pub series: Vec<Series>,
}

/// Grouped bars: one group per category, one bar per series, with optional error bars.
#[derive(Clone, Debug, PartialEq)]
pub struct BarChart {
    pub title: String,
    pub y_label: String,
    pub categories: Vec<String>,
    /// (series name, value per category, error per category (0: none)).
    pub series: Vec<(String, Vec<f64>, Vec<f64>)>,
    pub y_range: Option<(f64, f64)>,
}

/// A colour-blind-friendly palette: Okabe and Ito's eight, then five of Paul Tol's muted
/// scheme, for the failure kinds (thirteen).
const PALETTE: [RGBColor; 13] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(120, 120, 120),
    RGBColor(240, 228, 66),
    RGBColor(51, 34, 136),
    RGBColor(136, 34, 85),
    RGBColor(68, 170, 153),
    RGBColor(153, 153, 51),
    RGBColor(170, 68, 153),
];

fn colour(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font (a test renders with them).
        let _ = plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, FONT_TTF);
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_TTF);
    });
}

/// CSS that embeds the font for inline SVGs (base64 data URL).
pub fn font_face_css() -> String {
    format!(
        "@font-face {{ font-family: '{FONT_FAMILY}'; src: url(data:font/ttf;base64,{}) format('truetype'); }}",
        base64(FONT_TTF)
    )
}

/// Standard base64 (RFC 4648) of `bytes`.
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        out.push(A[(n >> 18) as usize & 63] as char);
        out.push(A[(n >> 12) as usize & 63] as char);
        out.push(if c.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if c.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

fn draw_err<E: std::fmt::Debug>(title: &str) -> impl Fn(E) -> VizError + '_ {
    move |e| VizError::Draw {
        title: title.to_string(),
        reason: format!("{e:?}"),
    }
}

/// An axis label: integers without decimals (epochs), else two decimals.
fn tick(x: f64) -> String {
    if (x - x.round()).abs() < 1e-9 {
        format!("{}", x.round() as i64)
    } else {
        format!("{x:.2}")
    }
}

fn bounds(chart: &LineChart) -> ((f64, f64), (f64, f64)) {
    let xs = chart
        .series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0));
    let (mut x0, mut x1) = (f64::INFINITY, f64::NEG_INFINITY);
    for x in xs {
        x0 = x0.min(x);
        x1 = x1.max(x);
    }
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let y = chart.y_range.unwrap_or_else(|| {
        let ys = chart.series.iter().flat_map(|s| {
            s.points
                .iter()
                .map(|p| p.1)
                .chain(s.band.iter().flat_map(|b| [b.1, b.2]))
        });
        let (mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY);
        for y in ys.filter(|y| y.is_finite()) {
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        if !y0.is_finite() {
            (y0, y1) = (0.0, 1.0);
        }
        // A flat line gets a range around its value (a padding of nothing would print one
        // tick label many times).
        let flat = (y1 - y0) <= 1e-9 * y0.abs().max(y1.abs()).max(1.0);
        let pad = if flat {
            (y0.abs() * 0.1).max(0.05)
        } else {
            (y1 - y0) * 0.05
        };
        (y0 - pad, y1 + pad)
    });
    ((x0, x1), y)
}

/// Font sizes and margins of a line chart: a whole figure, or one panel of a grid.
#[derive(Clone, Copy)]
struct LineStyle {
    caption: u32,
    label: u32,
    desc: u32,
    margin: u32,
    x_area: u32,
    y_area: u32,
    legend: bool,
}

const FULL: LineStyle = LineStyle {
    caption: 22,
    label: 14,
    desc: 16,
    margin: 12,
    x_area: 42,
    y_area: 56,
    legend: true,
};

const PANEL: LineStyle = LineStyle {
    caption: 16,
    label: 11,
    desc: 12,
    margin: 8,
    x_area: 30,
    y_area: 52,
    legend: false,
};

fn draw_lines<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &LineChart,
) -> Result<(), VizError> {
    let e = draw_err(&chart.title);
    root.fill(&WHITE).map_err(&e)?;
    draw_lines_in(root, chart, FULL)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// Panels in a grid under one title, with one legend of the series names (the first panel's).
fn draw_grid<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    grid: &GridChart,
) -> Result<(), VizError> {
    let e = draw_err(&grid.title);
    root.fill(&WHITE).map_err(&e)?;
    let titled = root.titled(&grid.title, (FONT_FAMILY, 22)).map_err(&e)?;
    let names: Vec<&str> = grid
        .panels
        .first()
        .map(|p| p.series.iter().map(|s| s.name.as_str()).collect())
        .unwrap_or_default();
    let (legend, body) = if names.len() > 1 || names.iter().any(|n| !n.is_empty()) {
        titled.split_vertically(28)
    } else {
        titled.split_vertically(0)
    };
    let mut x = 20;
    for (i, name) in names.iter().enumerate() {
        let col = colour(i);
        legend
            .draw(&Rectangle::new([(x, 8), (x + 18, 18)], col.filled()))
            .map_err(&e)?;
        legend
            .draw(&Text::new(
                name.to_string(),
                (x + 24, 6),
                (FONT_FAMILY, 14).into_font(),
            ))
            .map_err(&e)?;
        x += 40 + 9 * name.len() as i32;
    }
    let cols = grid.columns.max(1);
    let rows = grid.panels.len().div_ceil(cols).max(1);
    for (area, panel) in body.split_evenly((rows, cols)).iter().zip(&grid.panels) {
        draw_lines_in(area, panel, PANEL)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

fn draw_lines_in<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &LineChart,
    style: LineStyle,
) -> Result<(), VizError> {
    let e = draw_err(&chart.title);
    let ((x0, x1), (y0, y1)) = bounds(chart);
    let mut c = ChartBuilder::on(root)
        .caption(&chart.title, (FONT_FAMILY, style.caption))
        .margin(style.margin)
        .x_label_area_size(style.x_area)
        .y_label_area_size(style.y_area)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(&e)?;
    c.configure_mesh()
        .x_label_formatter(&|x| tick(*x))
        .y_label_formatter(&|y| short_number(*y))
        .x_desc(&chart.x_label)
        .y_desc(&chart.y_label)
        .label_style((FONT_FAMILY, style.label))
        .axis_desc_style((FONT_FAMILY, style.desc))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(&e)?;
    for (i, s) in chart.series.iter().enumerate() {
        let col = colour(i);
        if !s.band.is_empty() {
            let mut poly: Vec<(f64, f64)> = s.band.iter().map(|b| (b.0, b.2)).collect();
            poly.extend(s.band.iter().rev().map(|b| (b.0, b.1)));
            c.draw_series(std::iter::once(Polygon::new(poly, col.mix(0.18))))
                .map_err(&e)?;
        }
        c.draw_series(LineSeries::new(
            s.points.iter().copied(),
            col.stroke_width(2),
        ))
        .map_err(&e)?
        .label(&s.name)
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], col.stroke_width(3)));
        c.draw_series(s.points.iter().map(|&p| Circle::new(p, 3, col.filled())))
            .map_err(&e)?;
        // Stars: at the top of the plot, one row per series.
        let y_star = y1 - (y1 - y0) * (0.04 + 0.05 * i as f64);
        c.draw_series(
            s.marks
                .iter()
                .map(|&x| Text::new("*", (x, y_star), (FONT_FAMILY, 22).into_font().color(&col))),
        )
        .map_err(&e)?;
    }
    if style.legend && (chart.series.len() > 1 || chart.series.iter().any(|s| !s.name.is_empty())) {
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(200, 200, 200))
            .label_font((FONT_FAMILY, 14))
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(&e)?;
    }
    Ok(())
}

/// A y-axis label: at most four significant digits, large and small values in exponent form.
fn short_number(y: f64) -> String {
    let a = y.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{y:.1e}")
    } else if a >= 100.0 {
        format!("{y:.0}")
    } else if a >= 1.0 {
        format!("{y:.2}")
    } else {
        format!("{y:.3}")
    }
}

fn draw_bars<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &BarChart,
) -> Result<(), VizError> {
    let e = draw_err(&chart.title);
    root.fill(&WHITE).map_err(&e)?;
    let n_cat = chart.categories.len().max(1);
    let n_ser = chart.series.len().max(1);
    let (y0, y1) = chart.y_range.unwrap_or_else(|| {
        let top = chart
            .series
            .iter()
            .flat_map(|(_, v, err)| v.iter().zip(err).map(|(a, b)| a + b))
            .fold(0.0f64, f64::max);
        (0.0, (top * 1.1).max(1.0))
    });
    let mut c = ChartBuilder::on(root)
        .caption(&chart.title, (FONT_FAMILY, 22))
        .margin(12)
        .x_label_area_size(60)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..n_cat as f64, y0..y1)
        .map_err(&e)?;
    let cats = chart.categories.clone();
    c.configure_mesh()
        .disable_x_mesh()
        .x_labels(n_cat * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - i as f64 - 0.5).abs() < 1e-6 {
                cats.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(&chart.y_label)
        .label_style((FONT_FAMILY, 14))
        .axis_desc_style((FONT_FAMILY, 16))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(&e)?;
    let width = 0.8 / n_ser as f64;
    for (s, (name, values, errors)) in chart.series.iter().enumerate() {
        let col = colour(s);
        let left = |i: usize| i as f64 + 0.1 + width * s as f64;
        c.draw_series(values.iter().enumerate().map(|(i, &v)| {
            Rectangle::new(
                [(left(i), y0.max(0.0)), (left(i) + width * 0.92, v)],
                col.filled(),
            )
        }))
        .map_err(&e)?
        .label(name)
        .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 14, y + 6)], col.filled()));
        c.draw_series(
            values
                .iter()
                .zip(errors)
                .enumerate()
                .filter(|(_, (_, &err))| err > 0.0)
                .map(|(i, (&v, &err))| {
                    let x = left(i) + width * 0.46;
                    PathElement::new(vec![(x, v - err), (x, v + err)], BLACK.stroke_width(1))
                }),
        )
        .map_err(&e)?;
    }
    if chart.series.len() > 1 {
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(200, 200, 200))
            .label_font((FONT_FAMILY, 14))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Small multiples: line charts in a grid of `columns`, sharing one legend.
#[derive(Clone, Debug, PartialEq)]
pub struct GridChart {
    pub title: String,
    pub columns: usize,
    pub panels: Vec<LineChart>,
}

/// A chart of any kind.
#[derive(Clone, Debug, PartialEq)]
pub enum Chart {
    Lines(LineChart),
    Bars(BarChart),
    Grid(GridChart),
}

impl Chart {
    pub fn title(&self) -> &str {
        match self {
            Chart::Lines(c) => &c.title,
            Chart::Bars(c) => &c.title,
            Chart::Grid(c) => &c.title,
        }
    }

    /// Width and height in pixels: [`SIZE`], or 340 x 250 per panel of a grid.
    pub fn size(&self) -> (u32, u32) {
        match self {
            Chart::Grid(g) => {
                let cols = g.columns.max(1) as u32;
                let rows = g.panels.len().div_ceil(g.columns.max(1)).max(1) as u32;
                (cols * 340, rows * 250 + 60)
            }
            _ => SIZE,
        }
    }

    /// The chart as an SVG document.
    pub fn svg(&self) -> Result<String, VizError> {
        register_font();
        let mut out = String::new();
        {
            let root = SVGBackend::with_string(&mut out, self.size()).into_drawing_area();
            match self {
                Chart::Lines(c) => draw_lines(&root, c)?,
                Chart::Bars(c) => draw_bars(&root, c)?,
                Chart::Grid(c) => draw_grid(&root, c)?,
            }
        }
        Ok(out)
    }

    /// The chart as a PNG file's bytes, drawn with the embedded font.
    pub fn png(&self) -> Result<Vec<u8>, VizError> {
        register_font();
        let (w, h) = self.size();
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
            match self {
                Chart::Lines(c) => draw_lines(&root, c)?,
                Chart::Bars(c) => draw_bars(&root, c)?,
                Chart::Grid(c) => draw_grid(&root, c)?,
            }
        }
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, w, h);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let e = draw_err(self.title());
            let mut writer = enc.write_header().map_err(&e)?;
            writer.write_image_data(&rgb).map_err(&e)?;
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve() -> Chart {
        let mut s = Series::new("S-RN", vec![(0.0, 0.1), (1.0, 0.3), (2.0, 0.5)]);
        s.band = vec![(0.0, 0.05, 0.15), (1.0, 0.2, 0.4), (2.0, 0.4, 0.6)];
        s.marks = vec![2.0];
        Chart::Lines(LineChart {
            title: "global success".into(),
            x_label: "epoch".into(),
            y_label: "success rate".into(),
            y_range: Some((0.0, 1.0)),
            series: vec![s, Series::new("S-Flat", vec![(0.0, 0.0), (2.0, 0.1)])],
        })
    }

    #[test]
    fn charts_render_to_svg_and_png_the_same_every_time() {
        let c = curve();
        let svg = c.svg().unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("S-RN") && svg.contains("DejaVu Sans"));
        let png = c.png().unwrap();
        assert_eq!(&png[1..4], b"PNG");
        assert_eq!(png, c.png().unwrap(), "same chart, same bytes");
        let bars = Chart::Bars(BarChart {
            title: "transfer".into(),
            y_label: "success rate".into(),
            categories: vec!["S2&S2".into(), "P3".into()],
            series: vec![("S-GN".into(), vec![0.9, 0.7], vec![0.05, 0.1])],
            y_range: Some((0.0, 1.0)),
        });
        assert!(bars.svg().unwrap().contains("S2&amp;S2") || bars.svg().unwrap().contains("S2&S2"));
        assert!(bars.png().unwrap().len() > 1000);
    }

    #[test]
    fn the_png_text_uses_the_embedded_font() {
        // Drawing text must change pixels: with no usable font plotters draws none.
        let mut blank = curve();
        if let Chart::Lines(c) = &mut blank {
            c.title.clear();
        }
        assert_ne!(curve().png().unwrap(), blank.png().unwrap());
    }

    #[test]
    #[ignore = "writes VIZ_OUT/{curve,bars}.png for a look"]
    fn write_examples() {
        let dir = std::path::PathBuf::from(std::env::var("VIZ_OUT").unwrap_or("/tmp".into()));
        std::fs::write(dir.join("curve.png"), curve().png().unwrap()).unwrap();
    }

    #[test]
    fn base64_matches_rfc_4648() {
        assert_eq!(base64(b""), "");
        assert_eq!(base64(b"f"), "Zg==");
        assert_eq!(base64(b"fo"), "Zm8=");
        assert_eq!(base64(b"foobar"), "Zm9vYmFy");
    }
}
