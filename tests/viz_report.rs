//! The regression report renders in a browser: headless Chromium takes a screenshot of
//! `report.html`, and the screenshot shows the scene pictures (the robots' chain colour, drawn by
//! the wgpu renderer into the PNGs the page embeds) and the SVG plots (the pull and slip curves,
//! the planned-stiffness dots).

mod common;

use common::crate_path;
use flexloop_regress::run_suite;
use std::process::Command;

/// Pixels within 24 per channel of `colour` (antialiasing and scaling blend the edges; the
/// colours checked are at least 60 apart in some channel from each other and from grey).
fn count(pixels: &[[u8; 4]], colour: [u8; 3]) -> usize {
    pixels
        .iter()
        .filter(|p| (0..3).all(|i| (p[i] as i32 - colour[i] as i32).abs() <= 24))
        .count()
}

#[test]
fn the_report_renders_in_a_headless_browser() {
    let dir = std::env::temp_dir().join(format!("flexloop-report-{}", std::process::id()));
    let out = dir.join("out");
    let files = [
        crate_path("scenes/grasp-octagon-i.toml"),
        crate_path("scenes/grasp-sponge-i.toml"),
    ];
    let summary = run_suite(&files, Some(&out), 2, None, &|_| {}).unwrap();
    assert!(summary.scenes.iter().all(|s| s.picture_error.is_none()));
    let shot = dir.join("screenshot.png");
    let browser = std::env::var("FLEXLOOP_CHROMIUM").unwrap_or_else(|_| "chromium".into());
    // The flags a closed network and a root user need (no sandbox, no background connections).
    let status = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--window-size=1200,2000",
        ])
        .arg(format!("--user-data-dir={}", dir.join("profile").display()))
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}", out.join("report.html").display()))
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot start `{browser}` ({e}): the report test needs a headless browser, `apt-get install chromium` (or set FLEXLOOP_CHROMIUM to one)")
        });
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let (w, h, pixels) = common::read_png(&shot);
    assert_eq!((w, h), (1200, 2000));
    // Both scene pictures: thick chain links, hundreds of pixels each.
    let chain = count(&pixels, [40, 70, 160]);
    assert!(chain > 1000, "{chain} chain-coloured pixels");
    // The pull (blue) and slip (red) curves of the first scene, and its planned-stiffness dots.
    let pull = count(&pixels, [0x1f, 0x5f, 0xbf]);
    let slip = count(&pixels, [0xbf, 0x3f, 0x1f]);
    let dots = count(&pixels, [0x82, 0x32, 0xaa]);
    println!(
        "screenshot: {chain} chain, {pull} pull, {slip} slip, {dots} planned-stiffness pixels"
    );
    assert!(
        pull > 100 && slip > 100 && dots > 50,
        "{pull} {slip} {dots}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
