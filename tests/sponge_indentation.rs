//! A narrow stiff pad pressed into the sponge, against linear elasticity: the lattice's
//! indentation stiffness beside that of a finite-element model of the same block (plane stress,
//! bilinear squares, refined until it converges), both on a frictionless rigid base under a
//! frictionless rigid pad a third of the block wide.

mod common;

use common::crate_path;
use flexloop_scene::GraspObject;
use flexloop_sim::{SimSettings, Simulation, Sponge};
use rapier2d_f64::prelude::*;

/// Indentation stiffness (N/m) of an elastic square block of side `side`, depth `depth`, modulus
/// `e` and Poisson ratio `nu` on a frictionless rigid base (`u_y = 0` along the bottom, one
/// bottom node held in x), under a frictionless rigid pad of width `pad` centred on its top
/// (`u_y = −δ` there, `u_x` free), with `n × n` bilinear plane-stress elements. Solved by
/// conjugate gradients (Jacobi-preconditioned, matrix-free) to 1e-10 of the load's norm.
fn fem_indentation_stiffness(side: f64, depth: f64, e: f64, nu: f64, pad: f64, n: usize) -> f64 {
    let h = side / n as f64;
    let nodes = n + 1;
    let dofs = 2 * nodes * nodes;
    let c = e / (1.0 - nu * nu);
    let d = [
        [c, c * nu, 0.0],
        [c * nu, c, 0.0],
        [0.0, 0.0, c * (1.0 - nu) / 2.0],
    ];
    // Element stiffness of a square of side h, 2 × 2 Gauss points, nodes counter-clockwise
    // from the bottom left, dofs (x, y) per node.
    let mut ke = [[0.0f64; 8]; 8];
    let g = 1.0 / 3f64.sqrt();
    for (xi, eta) in [(-g, -g), (g, -g), (g, g), (-g, g)] {
        let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
        let mut b = [[0.0f64; 8]; 3];
        for (a, &(xa, ya)) in corners.iter().enumerate() {
            // dN/dx = (2/h) dN/dξ.
            let dx = 0.25 * xa * (1.0 + ya * eta) * 2.0 / h;
            let dy = 0.25 * ya * (1.0 + xa * xi) * 2.0 / h;
            b[0][2 * a] = dx;
            b[1][2 * a + 1] = dy;
            b[2][2 * a] = dy;
            b[2][2 * a + 1] = dx;
        }
        let weight = depth * (h / 2.0) * (h / 2.0);
        for i in 0..8 {
            for j in 0..8 {
                let mut s = 0.0;
                for p in 0..3 {
                    for q in 0..3 {
                        s += b[p][i] * d[p][q] * b[q][j];
                    }
                }
                ke[i][j] += weight * s;
            }
        }
    }
    let node = |i: usize, j: usize| j * nodes + i;
    let element_dofs = |i: usize, j: usize| {
        let ns = [
            node(i, j),
            node(i + 1, j),
            node(i + 1, j + 1),
            node(i, j + 1),
        ];
        let mut out = [0usize; 8];
        for (a, &m) in ns.iter().enumerate() {
            out[2 * a] = 2 * m;
            out[2 * a + 1] = 2 * m + 1;
        }
        out
    };
    let apply = |u: &[f64], out: &mut [f64]| {
        out.iter_mut().for_each(|x| *x = 0.0);
        for j in 0..n {
            for i in 0..n {
                let ed = element_dofs(i, j);
                for a in 0..8 {
                    let mut s = 0.0;
                    for b2 in 0..8 {
                        s += ke[a][b2] * u[ed[b2]];
                    }
                    out[ed[a]] += s;
                }
            }
        }
    };
    // Prescribed dofs: the base's u_y, the middle bottom node's u_x, the pad's u_y = −1.
    let mut fixed = vec![false; dofs];
    let mut u = vec![0.0; dofs];
    for i in 0..nodes {
        fixed[2 * node(i, 0) + 1] = true;
        let x = i as f64 * h - 0.5 * side;
        if x.abs() <= 0.5 * pad + 1e-12 {
            fixed[2 * node(i, n) + 1] = true;
            u[2 * node(i, n) + 1] = -1.0;
        }
    }
    fixed[2 * node(n / 2, 0)] = true;
    // K_ff u_f = −K_fp u_p by preconditioned conjugate gradients.
    let mut ku = vec![0.0; dofs];
    apply(&u, &mut ku);
    let mut diag = vec![0.0; dofs];
    for j in 0..n {
        for i in 0..n {
            for (a, &dof) in element_dofs(i, j).iter().enumerate() {
                diag[dof] += ke[a][a];
            }
        }
    }
    let free = |v: &mut [f64]| {
        for (x, &f) in v.iter_mut().zip(&fixed) {
            if f {
                *x = 0.0;
            }
        }
    };
    let mut r: Vec<f64> = ku.iter().map(|x| -x).collect();
    free(&mut r);
    let norm0 = r.iter().map(|x| x * x).sum::<f64>().sqrt();
    let mut z: Vec<f64> = r.iter().zip(&diag).map(|(r, d)| r / d).collect();
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut x = vec![0.0; dofs];
    let mut ap = vec![0.0; dofs];
    for _ in 0..20 * dofs {
        apply(&p, &mut ap);
        free(&mut ap);
        let alpha = rz / p.iter().zip(&ap).map(|(a, b)| a * b).sum::<f64>();
        for k in 0..dofs {
            x[k] += alpha * p[k];
            r[k] -= alpha * ap[k];
        }
        if r.iter().map(|x| x * x).sum::<f64>().sqrt() < 1e-10 * norm0 {
            break;
        }
        z = r.iter().zip(&diag).map(|(r, d)| r / d).collect();
        let rz_next: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        for k in 0..dofs {
            p[k] = z[k] + (rz_next / rz) * p[k];
        }
        rz = rz_next;
    }
    for k in 0..dofs {
        if !fixed[k] {
            u[k] = x[k];
        }
    }
    // The pad's force: the reactions at its nodes, for a unit indentation.
    apply(&u, &mut ku);
    let force: f64 = (0..nodes)
        .filter(|&i| (i as f64 * h - 0.5 * side).abs() <= 0.5 * pad + 1e-12)
        .map(|i| -ku[2 * node(i, n) + 1])
        .sum();
    force
}

#[test]
fn the_finite_element_reference_converges_and_gives_back_the_uniform_squeeze() {
    // A pad as wide as the block is the uniform squeeze: k = E A / L = E d exactly (plane
    // stress, frictionless faces), on any mesh. The third-wide pad's stiffness converges as
    // the mesh is refined, from above and as the element size (each halving halves the change:
    // the pad's edges make the stress singular there), so 2 k(48) − k(24) is its limit.
    let (side, depth, e, nu) = (0.05, 0.05, 30e3, 0.3);
    let full = fem_indentation_stiffness(side, depth, e, nu, side, 8);
    assert!(
        (full / (e * depth) - 1.0).abs() < 1e-8,
        "{full} against {}",
        e * depth
    );
    let ks: Vec<f64> = [12, 24, 48]
        .iter()
        .map(|&n| fem_indentation_stiffness(side, depth, e, nu, side / 3.0, n))
        .collect();
    println!("third-wide pad: {ks:?} N/m at 12, 24, 48 elements a side");
    assert!(ks[0] > ks[1] && ks[1] > ks[2]);
    let ratio = (ks[1] - ks[2]) / (ks[0] - ks[1]);
    assert!(ratio > 0.4 && ratio < 0.6, "{ratio}");
}

/// The limit of the finite-element indentation stiffness of the sponge scene's block under a
/// pad of width `pad`: Richardson's `2 k(48) − k(24)` for a first-order convergence.
fn reference(side: f64, depth: f64, e: f64, nu: f64, pad: f64) -> f64 {
    2.0 * fem_indentation_stiffness(side, depth, e, nu, pad, 48)
        - fem_indentation_stiffness(side, depth, e, nu, pad, 24)
}

/// The lattice's indentation stiffness (N/m): the sponge scene's block with `nodes` per side on a
/// fixed frictionless plate, a frictionless pad `cells` cells wide pressed on the middle of its
/// top by `force` N (it moves only vertically), after 1 s at `timestep`; the indentation is how
/// far the pressed nodes' centres come down against the bottom row's.
fn lattice_indentation_stiffness(
    nodes: usize,
    cells: usize,
    timestep: f64,
    force: f64,
) -> (f64, f64) {
    let scene = flexloop_scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let GraspObject::Sponge(mut spec) = scene.grasp.unwrap().object else {
        panic!("the sponge scene's object is a sponge");
    };
    spec.center = flexloop_model::mechanism::Point::new(0.0, 0.0);
    spec.nodes = nodes;
    let side = spec.side;
    let cell = side / nodes as f64;
    let mut sim = Simulation::new(SimSettings {
        timestep,
        ..SimSettings::default()
    });
    let sponge = Sponge::build(&mut sim.world, spec).unwrap();
    // A hair narrower than its cells, so that it does not catch the neighbours' corners.
    let pad = common::squeezing_plates(&mut sim.world, side, 0.5 * cells as f64 * cell * 0.98);
    let pressed: Vec<RigidBodyHandle> = (0..nodes)
        .filter(|&i| ((i as f64 + 0.5) * cell - 0.5 * side).abs() < 0.5 * cells as f64 * cell)
        .map(|i| sponge.nodes[(nodes - 1) * nodes + i])
        .collect();
    assert_eq!(pressed.len(), cells);
    let bottom: Vec<RigidBodyHandle> = sponge.nodes[..nodes].to_vec();
    let mean_y = |sim: &Simulation, hs: &[RigidBodyHandle]| {
        hs.iter()
            .map(|&h| sim.world.bodies[h].translation().y)
            .sum::<f64>()
            / hs.len() as f64
    };
    sim.sponges.push(sponge);
    sim.objects.push(("pad".into(), pad));
    let before = mean_y(&sim, &pressed) - mean_y(&sim, &bottom);
    sim.external = vec![(pad, flexloop_model::mechanism::Point::new(0.0, -force))];
    sim.run_for(1.0).unwrap();
    let after = mean_y(&sim, &pressed) - mean_y(&sim, &bottom);
    let depth = before - after;
    (force / depth, cells as f64 * cell)
}

#[test]
fn a_narrow_pad_indents_the_lattice_as_an_elastic_block_predicts() {
    // The scenes' 6 × 6 lattice under a pad two cells (16.7 mm, a third of the block) wide,
    // and an 8 × 8 lattice under pads of two and four cells (12.5 and 25 mm), pressed by
    // 0.3 N (about 0.3 mm): each within 10 % of the finite-element block's stiffness, the
    // bound set on the lattice's E and ν (measured −8.4 %, −1.8 % and −9.1 %: the lattice is
    // softer, as it is under the uniform squeeze, by 3.6 % and 2.7 %, and more so where the
    // pad's edges bend the surface, which its rigid node cells follow only cell by cell).
    let scene = flexloop_scene::load(crate_path("scenes/grasp-sponge-i.toml")).unwrap();
    let GraspObject::Sponge(spec) = scene.grasp.unwrap().object else {
        panic!("the sponge scene's object is a sponge");
    };
    for (nodes, cells, timestep) in [(6, 2, 1.25e-4), (8, 2, 5e-5), (8, 4, 5e-5)] {
        let (k, width) = lattice_indentation_stiffness(nodes, cells, timestep, 0.3);
        let fem = reference(spec.side, spec.depth, spec.youngs_modulus, 0.3, width);
        println!(
            "{nodes} × {nodes} lattice, pad {:.1} mm: {k:.1} N/m against the elastic block's {fem:.1} N/m ({:+.1} %)",
            1e3 * width,
            100.0 * (k / fem - 1.0)
        );
        assert!(
            (k / fem - 1.0).abs() < 0.10,
            "{nodes} nodes, {cells} cells: {k} N/m against {fem} N/m"
        );
    }
}
