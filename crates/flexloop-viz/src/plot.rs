//! SVG plots: line plots of series and stiffness targets against achieved, as plain SVG text
//! (no GPU needed), for the regression report and the comparison of runs.

use std::fmt::Write;

/// Escapes text for HTML and SVG.
pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// One series of a line plot: name, SVG colour, `(x, y)` points.
pub type Series<'a> = (&'a str, &'a str, Vec<(f64, f64)>);

/// A line plot of `(x, y)` series as SVG, with labelled axes and four ticks each; the y axis
/// starts at 0 (or below, for negative values).
pub fn line_plot_svg(title: &str, x_label: &str, y_label: &str, series: &[Series<'_>]) -> String {
    plot_svg(title, x_label, y_label, series, 0.0)
}

/// As [`line_plot_svg`], the y axis fitted to the values (for quantities far from 0, such as
/// logarithms of stiffness).
pub fn line_plot_svg_fitted(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> String {
    plot_svg(title, x_label, y_label, series, f64::INFINITY)
}

/// The plot, its y axis reaching down to `y_floor` at least.
fn plot_svg(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    y_floor: f64,
) -> String {
    let (w, h, ml, mr, mt, mb) = (460.0, 260.0, 60.0, 20.0, 30.0, 45.0);
    let pts = series.iter().flat_map(|s| s.2.iter().copied());
    let (mut x0, mut x1, mut y0, mut y1) =
        (f64::INFINITY, f64::NEG_INFINITY, y_floor, f64::NEG_INFINITY);
    for (x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x1.is_nan() || x1 <= x0 {
        x0 = if x0.is_finite() { x0 } else { 0.0 };
        x1 = x0 + 1.0;
    }
    if !y0.is_finite() {
        y0 = 0.0;
    }
    if y1.is_nan() || y1 <= y0 {
        y1 = y0 + 1.0;
    }
    let px = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">"#
    );
    let _ = write!(
        s,
        r#"<text x="{}" y="18" font-size="13">{}</text>"#,
        ml,
        esc(title)
    );
    let _ = write!(
        s,
        r#"<line x1="{ml}" y1="{}" x2="{}" y2="{}" stroke="black"/><line x1="{ml}" y1="{mt}" x2="{ml}" y2="{}" stroke="black"/>"#,
        h - mb,
        w - mr,
        h - mb,
        h - mb
    );
    for i in 0..=4 {
        let xv = x0 + (x1 - x0) * i as f64 / 4.0;
        let yv = y0 + (y1 - y0) * i as f64 / 4.0;
        let _ = write!(
            s,
            r#"<text x="{:.1}" y="{}" text-anchor="middle">{:.2}</text>"#,
            px(xv),
            h - mb + 15.0,
            xv
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="{:.1}" text-anchor="end">{:.2}</text>"#,
            ml - 5.0,
            py(yv) + 4.0,
            yv
        );
    }
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        0.5 * (ml + w - mr),
        h - 8.0,
        esc(x_label)
    );
    let _ = write!(
        s,
        r#"<text x="14" y="{}" transform="rotate(-90 14 {})" text-anchor="middle">{}</text>"#,
        0.5 * (mt + h - mb),
        0.5 * (mt + h - mb),
        esc(y_label)
    );
    for (i, (name, colour, data)) in series.iter().enumerate() {
        let path: Vec<String> = data
            .iter()
            .map(|&(x, y)| format!("{:.1},{:.1}", px(x), py(y)))
            .collect();
        let _ = write!(
            s,
            r#"<polyline fill="none" stroke="{colour}" stroke-width="1.5" points="{}"/>"#,
            path.join(" ")
        );
        let _ = write!(
            s,
            r#"<text x="{}" y="{}" fill="{colour}">{}</text>"#,
            w - mr - 120.0,
            mt + 14.0 * (i as f64 + 1.0),
            esc(name)
        );
    }
    s.push_str("</svg>");
    s
}

/// Targets against achieved stiffness per control point, log scale, as SVG.
pub fn stiffness_plot_svg(title: &str, rows: &[(usize, f64, Option<f64>)]) -> String {
    let (w, h, ml, mb, mt) = (300.0, 260.0, 60.0, 45.0, 30.0);
    let (lo, hi) = (1.0f64, 5.0f64); // log10 N/m
    let py = |k: f64| h - mb - (k.max(10.0).log10() - lo) / (hi - lo) * (h - mt - mb);
    let mut s = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="11">"#
    );
    let _ = write!(
        s,
        r#"<text x="{ml}" y="18" font-size="13">{}</text>"#,
        esc(title)
    );
    let _ = write!(
        s,
        r#"<line x1="{ml}" y1="{}" x2="{}" y2="{}" stroke="black"/>"#,
        h - mb,
        w - 10.0,
        h - mb
    );
    for e in 1..=5 {
        let y = py(10f64.powi(e));
        let _ = write!(
            s,
            r##"<text x="{}" y="{:.1}" text-anchor="end">1e{e}</text><line x1="{ml}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#ddd"/>"##,
            ml - 5.0,
            y + 4.0,
            w - 10.0
        );
    }
    let step = (w - ml - 20.0) / rows.len().max(1) as f64;
    for (i, &(point, target, achieved)) in rows.iter().enumerate() {
        let x = ml + step * (i as f64 + 0.5);
        let _ = write!(
            s,
            r#"<rect x="{:.1}" y="{:.1}" width="12" height="3" fill="black"/>"#,
            x - 6.0,
            py(target) - 1.5
        );
        if let Some(a) = achieved {
            let _ = write!(
                s,
                r##"<circle cx="{x:.1}" cy="{:.1}" r="4" fill="#8232aa"/>"##,
                py(a)
            );
        }
        let _ = write!(
            s,
            r#"<text x="{x:.1}" y="{}" text-anchor="middle">P{point}</text>"#,
            h - mb + 15.0
        );
    }
    let _ = write!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">bar: target, dot: planned (N/m)</text></svg>"#,
        0.5 * (ml + w),
        h - 8.0
    );
    s
}
