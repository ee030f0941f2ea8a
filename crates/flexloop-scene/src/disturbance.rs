//! How a grasp disturbs the object it holds, once the hold is over: a pull, a shake or a twist
//! (the `[grasp]` keys `disturbance`, `pull_direction` and `shake_hz`), as validated data.
//!
//! Every disturbance ramps one load at `pull_rate` up to `pull_max` (N): the pull's force, the
//! shake's amplitude, or, for the twist, the tangential force its two faces bear together (the
//! torque over the object's half-height), so that the margin over the squeeze compares with 2μ
//! whatever the disturbance.

use crate::spec::{Finite, GraspSpecFile};
use crate::{Context, SceneError};
use flexloop_model::mechanism::Point;
use toml::Spanned;

/// A way to disturb the held object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Disturbance {
    /// A force `load × direction` on the object, the load growing steadily: the paper's pull.
    Pull {
        /// The force's direction, world frame (unit).
        direction: Point,
    },
    /// A force swinging through ± the load along `direction`, `load × sin(2π hz t)` (t from the
    /// shake's start), the load growing as a pull's does.
    Shake {
        /// The force's direction, world frame (unit).
        direction: Point,
        /// The swing's frequency, Hz.
        hz: f64,
    },
    /// A torque about the object's axis, counter-clockwise, of
    /// [`GraspSpec::twist_torque`](crate::GraspSpec::twist_torque)`(load)` = load × the
    /// object's half-height, N·m; its slip is the arc the object's faces turn through against
    /// the pads.
    Twist,
}

impl Disturbance {
    /// Its `disturbance` key's value: `pull`, `shake` or `twist`.
    pub fn name(&self) -> &'static str {
        match self {
            Disturbance::Pull { .. } => "pull",
            Disturbance::Shake { .. } => "shake",
            Disturbance::Twist => "twist",
        }
    }

    /// The force's direction (unit), for a pull or a shake; `None` for a twist.
    pub fn direction(&self) -> Option<Point> {
        match *self {
            Disturbance::Pull { direction } | Disturbance::Shake { direction, .. } => {
                Some(direction)
            }
            Disturbance::Twist => None,
        }
    }
}

/// The `disturbance` key when the scene leaves it out.
const DEFAULT_DISTURBANCE: &str = "pull";

impl Context<'_> {
    /// The `[grasp]` section's disturbance, its keys checked against each other.
    pub(crate) fn disturbance(&self, g: &GraspSpecFile) -> Result<Disturbance, SceneError> {
        self.refuse_retired(g)?;
        let kind = g
            .disturbance
            .as_ref()
            .map_or(DEFAULT_DISTURBANCE, |k| k.get_ref().as_str());
        let at_kind = || {
            g.disturbance
                .as_ref()
                .map_or(self.grasp_header(), |k| k.span())
        };
        if let (Some(hz), false) = (&g.shake_hz, kind == "shake") {
            return Err(self.error(
                hz.span(),
                &format!("shake_hz is given but the disturbance is `{kind}`: set disturbance = \"shake\" or remove shake_hz"),
            ));
        }
        match kind {
            "pull" => Ok(Disturbance::Pull {
                direction: self.pull_direction(g, kind, at_kind())?,
            }),
            "shake" => {
                let hz = g.shake_hz.as_ref().ok_or_else(|| {
                    self.error(
                        at_kind(),
                        "a shake needs its frequency: add shake_hz (Hz), e.g. shake_hz = 4.0",
                    )
                })?;
                Ok(Disturbance::Shake {
                    direction: self.pull_direction(g, kind, at_kind())?,
                    hz: hz.get_ref().0,
                })
            }
            "twist" => match &g.pull_direction {
                Some(d) => Err(self.error(
                    d.span(),
                    "a twist is a torque about the object's axis and has no direction: remove pull_direction",
                )),
                None => Ok(Disturbance::Twist),
            },
            other => Err(self.error(
                at_kind(),
                &format!("unknown disturbance `{other}`: use `pull`, `shake` or `twist`"),
            )),
        }
    }

    /// The pull or shake's direction (normalised), which it must give.
    fn pull_direction(
        &self,
        g: &GraspSpecFile,
        kind: &str,
        at_kind: std::ops::Range<usize>,
    ) -> Result<Point, SceneError> {
        let d: &Spanned<[Finite; 2]> = g.pull_direction.as_ref().ok_or_else(|| {
            self.error(
                at_kind,
                &format!("a {kind} needs its direction: add pull_direction, e.g. pull_direction = [1.0, 0.0]"),
            )
        })?;
        let [x, y] = d.get_ref().map(|v| v.0);
        let v = Point::new(x, y);
        if v.norm() == 0.0 {
            return Err(self.error(
                d.span(),
                "pull_direction is zero: give a direction such as [1.0, 0.0]",
            ));
        }
        Ok(v.normalize())
    }

    /// The keys of earlier scene files that the `disturbance` key replaced, refused with the
    /// new spelling.
    fn refuse_retired(&self, g: &GraspSpecFile) -> Result<(), SceneError> {
        if let Some(k) = &g.pull_shake_hz {
            return Err(self.error(
                k.span(),
                "pull_shake_hz is now spelled disturbance = \"shake\" with shake_hz = HZ: replace the key with those two",
            ));
        }
        if let Some(k) = &g.pull_twist {
            return Err(self.error(
                k.span(),
                "pull_twist is now spelled disturbance = \"twist\" (without pull_direction): replace the key with it",
            ));
        }
        Ok(())
    }

    /// Where the `[grasp]` header is, for an error about a key the section lacks.
    fn grasp_header(&self) -> std::ops::Range<usize> {
        let at = self.text.find("[grasp]").unwrap_or(0);
        at..at
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A bundled grasp scene's path and text (read where it lies, so its materials file is found).
    fn octagon() -> (PathBuf, String) {
        let path =
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../scenes/grasp-octagon-i.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("pull_direction = [1.0, 0.0]\n"));
        (path, text)
    }

    fn disturbance_of(edit: impl Fn(&str) -> String) -> Result<Disturbance, String> {
        let (path, text) = octagon();
        crate::parse(&edit(&text), &path)
            .map(|s| s.grasp.unwrap().disturbance)
            .map_err(|e| e.to_string())
    }

    /// Replaces the bundled pull's direction line.
    fn with(keys: &str) -> impl Fn(&str) -> String + '_ {
        move |t: &str| t.replace("pull_direction = [1.0, 0.0]\n", keys)
    }

    #[test]
    fn a_scene_without_the_key_pulls_along_its_direction() {
        let d = disturbance_of(|t| t.replace("[1.0, 0.0]", "[3.0, 4.0]")).unwrap();
        assert_eq!(
            d,
            Disturbance::Pull {
                direction: Point::new(0.6, 0.8)
            }
        );
    }

    #[test]
    fn a_shake_takes_its_direction_and_frequency() {
        let d = disturbance_of(with(
            "disturbance = \"shake\"\nshake_hz = 4.0\npull_direction = [0.0, 2.0]\n",
        ))
        .unwrap();
        assert_eq!(
            d,
            Disturbance::Shake {
                direction: Point::new(0.0, 1.0),
                hz: 4.0
            }
        );
    }

    #[test]
    fn a_twist_has_no_direction() {
        assert_eq!(
            disturbance_of(with("disturbance = \"twist\"\n")).unwrap(),
            Disturbance::Twist
        );
        let e = disturbance_of(with(
            "disturbance = \"twist\"\npull_direction = [1.0, 0.0]\n",
        ))
        .unwrap_err();
        assert!(e.contains("remove pull_direction"), "{e}");
    }

    #[test]
    fn contradictory_or_missing_keys_are_refused_with_the_fix() {
        let cases = [
            (
                "disturbance = \"shake\"\npull_direction = [1.0, 0.0]\n",
                "add shake_hz",
            ),
            (
                "shake_hz = 4.0\npull_direction = [1.0, 0.0]\n",
                "set disturbance = \"shake\" or remove shake_hz",
            ),
            (
                "disturbance = \"shake\"\nshake_hz = 4.0\n",
                "add pull_direction",
            ),
            ("", "a pull needs its direction"),
            (
                "disturbance = \"push\"\npull_direction = [1.0, 0.0]\n",
                "use `pull`, `shake` or `twist`",
            ),
            ("pull_direction = [0.0, 0.0]\n", "pull_direction is zero"),
            (
                "disturbance = \"shake\"\nshake_hz = 0.0\npull_direction = [1.0, 0.0]\n",
                "greater than 0",
            ),
        ];
        for (keys, fix) in cases {
            let e = disturbance_of(with(keys)).unwrap_err();
            assert!(e.contains(fix), "{keys:?}: {e}");
            assert!(e.contains("grasp-octagon-i.toml:"), "{e}");
        }
    }

    #[test]
    fn the_retired_keys_name_their_new_spelling_at_their_line() {
        let (_, text) = octagon();
        let line = text
            .lines()
            .position(|l| l.starts_with("slip_distance"))
            .unwrap()
            + 1;
        for (key, new) in [
            (
                "pull_shake_hz = 4.0",
                "disturbance = \"shake\" with shake_hz = HZ",
            ),
            ("pull_twist = true", "disturbance = \"twist\""),
        ] {
            let e = disturbance_of(|t| {
                t.replace(
                    "slip_distance = 0.005\n",
                    &format!("slip_distance = 0.005\n{key}\n"),
                )
            })
            .unwrap_err();
            assert!(e.contains(new), "{e}");
            assert!(e.contains(&format!(":{}:", line + 1)), "{e}");
        }
    }
}
