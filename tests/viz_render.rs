//! The offscreen wgpu renderer (Mesa's software Vulkan where there is no GPU): pixels at known
//! geometry.

mod common;

use flexloop_model::mechanism::Point;
use flexloop_rig::WorldObserver;
use flexloop_sim::{SimRig, Simulation};
use flexloop_viz::frame::{BACKGROUND, CHAIN_COLOUR, SPRING_COLOUR};
use flexloop_viz::{Disc, Frame, Polyline, Renderer, View};

#[test]
fn a_thick_line_and_a_disc_land_on_their_pixels() {
    let renderer = Renderer::new().expect("a graphics adapter (mesa-vulkan-drivers on CI)");
    let red = [200, 10, 10, 255];
    let blue = [10, 10, 200, 255];
    let frame = Frame {
        lines: vec![Polyline {
            points: vec![Point::new(-0.1, 0.0), Point::new(0.1, 0.0)],
            closed: false,
            width_px: 9.0,
            colour: red,
        }],
        discs: vec![Disc {
            center: Point::new(0.0, 0.05),
            radius_px: 6.0,
            colour: blue,
        }],
        caption: None,
    };
    // 1000 px per metre, centred at the origin: the line spans x = 100..300 at y = 150.
    let view = View {
        scale: 1000.0,
        center: Point::zeros(),
        width: 400,
        height: 300,
    };
    let img = renderer.render_view(&frame, &view).unwrap();
    assert_eq!((img.width, img.height), (400, 300));
    assert_eq!(img.pixel(200, 150), red, "inside the line");
    assert_eq!(img.pixel(120, 152), red, "inside the line, off its axis");
    assert_eq!(img.pixel(200, 170), BACKGROUND, "20 px below the line");
    assert_eq!(img.pixel(350, 150), BACKGROUND, "beyond the line's end");
    assert_eq!(img.pixel(200, 100), blue, "the disc at (0, 0.05)");
    // Antialiased edges: the line covers y = 145.5..154.5, so row 154 is half covered and
    // blends the two colours.
    let edge = img.pixel(200, 154);
    assert!(edge != red && edge != BACKGROUND, "{edge:?}");
}

#[test]
fn a_rendered_robot_has_its_links_where_the_simulation_has_them() {
    let renderer = Renderer::new().unwrap();
    let scene = common::paper_scene();
    let sim = Simulation::from_scene(&scene).unwrap();
    let names: Vec<&str> = scene.robots.iter().map(|r| r.name.as_str()).collect();
    let rig = SimRig::new(sim, &names, scene.simulation.timestep).unwrap();
    let frame = Frame::from_snapshot(&rig.snapshot());
    let img = renderer.render(&frame, 800, 600).unwrap();
    let view = View::fit(&frame, 800, 600).unwrap();
    let sim = rig.simulation();
    let r = &sim.robots[0];
    // A point a quarter along a link (the control points sit at the midpoints, drawn on top).
    let along = |h: rapier2d_f64::prelude::RigidBodyHandle, len: f64| {
        let b = &sim.world.bodies[h];
        let t = b.translation();
        let a = b.rotation().angle();
        Point::new(t.x + 0.25 * len * a.cos(), t.y + 0.25 * len * a.sin())
    };
    let (x, y) = view.to_pixel(along(r.left_links[0], 0.1));
    assert_eq!(img.pixel(x.round() as u32, y.round() as u32), CHAIN_COLOUR);
    let (x, y) = view.to_pixel(along(r.spring_links[1], 0.05));
    assert_eq!(img.pixel(x.round() as u32, y.round() as u32), SPRING_COLOUR);
    let dir = std::env::temp_dir().join(format!("flexloop-render-{}", std::process::id()));
    let path = dir.join("robot.png");
    img.save_png(&path).unwrap();
    assert!(std::fs::metadata(&path).unwrap().len() > 1000);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn render_cli_writes_a_png_and_refuses_bad_sizes() {
    let dir = std::env::temp_dir().join(format!("flexloop-render-cli-{}", std::process::id()));
    let out = dir.join("bench.png");
    let (code, stdout, err) = common::flexloop(&[
        "render",
        "scenes/bench-two-robots-box.toml",
        "--at",
        "0.05",
        "--out",
        out.to_str().unwrap(),
        "--width",
        "320",
        "--height",
        "240",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("320x240"));
    let bytes = std::fs::read(&out).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let (code, _, err) = common::flexloop(&[
        "render",
        "scenes/bench-two-robots-box.toml",
        "--out",
        out.to_str().unwrap(),
        "--width",
        "0",
    ]);
    assert_eq!(code, 2);
    assert!(err.contains("--width"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_captioned_picture_carries_its_title_scale_bar_and_legend() {
    // A spring-part-coloured line 0.2 m long with a caption, at 800 × 600: the drawing fits the
    // part the caption leaves free (left of the 250 px legend, between 40 px bands); the legend
    // names the one colour used with a swatch of it at the right; the scale bar is a round
    // length (at most a quarter of the free width: 0.05 m here) drawn at the view's own scale;
    // the title is set in dark cells at the top left.
    use flexloop_viz::frame::SPRING_COLOUR;
    use flexloop_viz::Caption;
    let renderer = Renderer::new().expect("a graphics adapter (mesa-vulkan-drivers on CI)");
    let frame = Frame {
        lines: vec![Polyline {
            points: vec![Point::new(-0.1, 0.0), Point::new(0.1, 0.0)],
            closed: false,
            width_px: 6.0,
            colour: SPRING_COLOUR,
        }],
        discs: Vec::new(),
        caption: Some(Caption {
            title: "scene".into(),
            time_s: Some(1.5),
        }),
    };
    let view = View::fit(&frame, 800, 600).unwrap();
    // 550 free pixels for 0.2 m, 90 % of them used.
    assert!(
        (view.scale - 0.9 * 550.0 / 0.2).abs() < 1e-9,
        "{}",
        view.scale
    );
    let img = renderer.render_view(&frame, &view).unwrap();
    let dark = |p: [u8; 4]| p[0] < 100 && p[1] < 100 && p[2] < 100;
    // The line's ends are inside the free part.
    let (left, _) = view.to_pixel(Point::new(-0.1, 0.0));
    let (right, _) = view.to_pixel(Point::new(0.1, 0.0));
    assert!(left > 0.0 && right < 800.0 - 250.0, "{left}..{right}");
    assert_eq!(img.pixel(((left + right) / 2.0) as u32, 300), SPRING_COLOUR);
    // The legend's swatch: 8 × 14 px at (560, 40).
    assert_eq!(img.pixel(564, 47), SPRING_COLOUR);
    // The scale bar: 0.05 m at the view's scale, from x = 10 along y = 600 − 10 − 14 + 4 .. +10.
    let bar = 0.05 * view.scale;
    let y = 600 - 10 - 14 + 6;
    assert!(dark(img.pixel(12, y)));
    assert!(dark(img.pixel((10.0 + bar - 3.0) as u32, y)));
    assert!(!dark(img.pixel((10.0 + bar + 4.0) as u32, y)));
    // Some of the title's cells are lit.
    let lit = (10..80)
        .flat_map(|x| (10..24).map(move |y| (x, y)))
        .filter(|&(x, y)| dark(img.pixel(x, y)))
        .count();
    assert!(lit > 50, "{lit} title pixels");
}
