use flexloop::mechanism::Point;
use flexloop::sim::*;
fn main() {
    let dt: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(2.5e-4);
    let fric = std::env::args().nth(2).is_some();
    let mut sim = Simulation::new(SimSettings {
        timestep: dt,
        ..SimSettings::default()
    });
    let spec = SpongeSpec {
        center: Point::new(0.0, 0.2),
        side: 0.05,
        depth: 0.05,
        nodes: 4,
        density: 30.0,
        youngs_modulus: 30e3,
        friction: 0.8,
        damping_ratio: 0.3,
    };
    let s = Sponge::build(&mut sim.world, spec).unwrap();
    if fric {
        for &h in &s.nodes {
            sim.table_friction.push((h, 0.6 * s.node_mass * 9.81));
        }
    }
    // kick one node
    sim.world.bodies[s.nodes[0]].set_linvel(rapier2d_f64::math::Vector::new(0.1, 0.0), true);
    sim.sponges.push(s);
    for i in 0..8 {
        sim.run_for(0.1).unwrap();
        println!(
            "t={:.1} extent x {:.5} y {:.5} c {:?}",
            sim.time,
            sim.sponges[0].extent(&sim.world, Point::x()),
            sim.sponges[0].extent(&sim.world, Point::y()),
            sim.sponges[0].centroid(&sim.world)
        );
        let _ = i;
    }
}
