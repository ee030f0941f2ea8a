//! The robustness study against physics: the margin's slope over friction is Coulomb's, a run
//! is a function of its index alone, and a bad section is refused naming the key and the fix.

mod common;

use common::data;
use flexloop_study::{self as study, StudyError};
use std::path::Path;

/// With friction alone drawn, the margin of a flat-pad grasp is Coulomb's 2μN: its slope over
/// μ is twice the squeeze, times the grasp's Coulomb ratio (margin over 2μN). The regression
/// suite's window for that ratio under a tangential pull is 0.8 to 1.0 (docs/regress.md: the
/// slide is detected after a slip of 5 mm, the pads' creep bears a little beyond the bound at
/// most); the slope must lie in that window too, widened by 5 % above for the squeeze's own
/// spread over the runs (its sd here is under 1 %).
#[test]
fn the_margin_grows_with_friction_as_coulomb_bounds_it() {
    let (_, s) = study::load(&data("robustness-friction.toml")).unwrap();
    let rows: Vec<_> = (0..s.runs()).map(|i| s.run(i).unwrap()).collect();
    let pts: Vec<(f64, f64, f64)> = rows
        .iter()
        .map(|r| {
            (
                r["drawn"]["friction"].as_f64().unwrap(),
                r["margin_n"].as_f64().unwrap_or_else(|| panic!("{r}")),
                r["squeeze_n"].as_f64().unwrap(),
            )
        })
        .collect();
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>()
        / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    let squeeze = pts.iter().map(|p| p.2).sum::<f64>() / n;
    let ratio = slope / (2.0 * squeeze);
    println!(
        "margin slope {slope:.3} N per unit μ, 2N = {:.3} N: ratio {ratio:.3}",
        2.0 * squeeze
    );
    assert!((0.8..=1.05).contains(&ratio), "{ratio} ({pts:?})");
    // The report's regression finds the same slope (one parameter: least squares is the slope).
    let report = s.report(&rows).unwrap();
    let sens = &report.json["sensitivity"][0];
    assert_eq!(sens["parameter"], "friction");
    let fitted = sens["slope_n_per_unit"].as_f64().unwrap();
    assert!(
        (fitted - slope).abs() <= 1e-9 * slope.abs(),
        "{fitted} vs {slope}"
    );
}

/// A run is a function of the study file and its index: run 3 twice, and after other runs,
/// draws the same values and gives the same row.
#[test]
fn a_run_is_the_same_whatever_ran_before_it() {
    let (_, s) = study::load(&data("robustness-friction.toml")).unwrap();
    let first = s.run(3).unwrap();
    let _ = s.run(0).unwrap();
    assert_eq!(s.run(3).unwrap(), first);
}

fn refused(section: &str) -> String {
    let dir = std::env::temp_dir().join(format!("flexloop-study-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("bad-{}.toml", section.len()));
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes/grasp-octagon-ii.toml");
    std::fs::write(
        &path,
        format!(
            "[study]\nkind = \"robustness\"\nname = \"bad\"\nscene = {:?}\n\n[robustness]\n{section}\n",
            scene.canonicalize().unwrap()
        ),
    )
    .unwrap();
    match study::load(&path) {
        Err(e @ StudyError::Invalid { .. }) => {
            let text = e.to_string();
            assert!(text.contains(&path.display().to_string()), "{text}");
            text
        }
        Err(e) => panic!("refused for another reason: {e}"),
        Ok(_) => panic!("accepted: {section}"),
    }
}

#[test]
fn a_bad_robustness_section_is_refused_naming_the_key_and_the_fix() {
    let e = refused("samples = 4\nfricton = { uniform = [0.2, 0.4] }");
    assert!(e.contains("`fricton`") && e.contains("friction"), "{e}");
    let e = refused("samples = 0\nfriction = { uniform = [0.2, 0.4] }");
    assert!(e.contains("samples must be"), "{e}");
    let e = refused("samples = 4\nfriction = { normal = [0.3, 0.0] }");
    assert!(e.contains("SD > 0"), "{e}");
    let e = refused("samples = 4\nfriction = { normal = [0.3, 0.2] }");
    assert!(e.contains("must stay above 0"), "{e}");
    let e = refused("samples = 4");
    assert!(e.contains("varies nothing"), "{e}");
}
