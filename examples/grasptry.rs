fn main() {
    for path in std::env::args().skip(1) {
        let scene = flexloop::scene::load(&path).unwrap();
        let t0 = std::time::Instant::now();
        let run = flexloop::sim::grasp::run_grasp(&scene, scene.grasp.as_ref().unwrap());
        match run {
            Ok(r) => {
                let m = &r.metrics;
                println!("{}: held {} margin {:.3} N capped {} slip {:.4} squeeze {:.3} N pen {:.2e} comp {:.2e} contacts {} in {:?} ({} steps)", scene.name, m.held, m.grasp_margin_n, m.margin_capped, m.slip_m, m.squeeze_force_n, m.penetration_m, m.compression_m, m.contact_points, t0.elapsed(), m.steps);
                for c in &m.contacts {
                    if c.force_n > 1e-3 {
                        print!(" r{}P{}={:.3}", c.robot, c.point, c.force_n);
                    }
                }
                println!();
                if std::env::var("SERIES").is_ok() {
                    for row in r.series.iter().step_by(10) {
                        println!("  t={:.2} {} pull {:.2} obj ({:.4},{:.4}) slip {:.4} lower {:.3} upper {:.3}", row.time_s, row.phase, row.pull_n, row.object_x_m, row.object_y_m, row.slip_m, row.lower_contact_n, row.upper_contact_n);
                    }
                }
            }
            Err(e) => println!("{}: error {e}", scene.name),
        }
    }
}
#[allow(dead_code)]
fn dump() {}
