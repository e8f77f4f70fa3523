//! The `crosscheck` command as a library function: the cross-check on one
//! mesh or on a sequence of refined meshes (continuous mode's discretisation
//! study), the optional camera check beside it, and the overall verdict over
//! every bounce of every level. The binary parses arguments, calls
//! [`crosscheck_command`] and prints what it returns.

use super::calibrate::{run_crosscheck, CrossCheckConfig, MAX_BOUNCES};
use super::{overall, BounceCheck, CrossCheckReport, Outcome};
use crate::error::Error;
use crate::operator::hierarchical::{HierarchicalConfig, HierarchicalStats, DEFAULT_EPS};
use crate::patches::Discretisation;
use crate::scene::{Camera, Scene};
use crate::trace::render::{render_paired, ImageCheck};
use crate::trace::{Mode, Tracer};
use crate::Result;

/// Most mesh levels (each has 4× the patches of the one before).
pub const MAX_LEVELS: usize = 4;

/// The pixel-by-pixel check of a camera render against the operator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct CameraRequest {
    /// Pixels of the shorter image side (the aspect ratio is the scene's).
    pub resolution: u32,
    /// Samples per pixel.
    pub spp: usize,
}

/// What to run.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CrossCheckRequest {
    /// The cross-check's settings (level 0's discretisation).
    pub config: CrossCheckConfig,
    /// Mesh levels, 1..=[`MAX_LEVELS`]: level l has 4ˡ × the patches of
    /// level 0 (edge length / 2ˡ).
    pub levels: usize,
    /// The camera check on level 0 (discrete mode only), if wanted.
    pub camera: Option<CameraRequest>,
}

impl CrossCheckRequest {
    /// The request, or an error naming the flag that makes it impossible.
    pub fn checked(self) -> Result<Self> {
        if self.levels == 0 || self.levels > MAX_LEVELS {
            return Err(Error::config(
                "--levels",
                format!("{} is not in 1..={MAX_LEVELS}", self.levels),
            ));
        }
        if let Some(c) = self.camera {
            if self.config.hierarchical.is_some() {
                return Err(Error::config(
                    "--camera",
                    "the pixel-by-pixel check follows the dense chain, not the hierarchical one; drop --camera with --operator hierarchical",
                ));
            }
            if self.config.mode != Mode::Discrete {
                return Err(Error::config(
                    "--camera",
                    "the pixel-by-pixel check is exact only in --mode discrete",
                ));
            }
            if c.resolution == 0 {
                return Err(Error::config(
                    "--camera-resolution",
                    "must be at least 1 pixel",
                ));
            }
        }
        Ok(self)
    }
}

/// One mesh level's cross-check.
#[derive(Clone, Debug)]
pub struct LevelRun {
    /// Its patches.
    pub patches: usize,
    /// Seconds the paths took.
    pub mc_seconds: f64,
    /// Bounces in the report before trailing unreached ones were dropped
    /// (equal to `report.bounces.len()` when none were).
    pub bounces_before_trim: usize,
    /// The backend of K checked: "dense", "cells" or "hierarchical".
    pub operator: &'static str,
    /// The hierarchical operator's ε and counts (its backend only).
    pub hierarchical: Option<HierarchicalStats>,
    /// The verdict at this level.
    pub report: CrossCheckReport,
}

/// A level in the command's JSON (`levels`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct LevelSummary {
    /// Its patches.
    pub patches: usize,
    /// Noise-debiased relative L2 difference per bounce.
    pub rel_diff_debiased: Vec<f64>,
    /// The level's outcome.
    pub outcome: Outcome,
    /// outcome == pass.
    pub pass: bool,
}

/// The camera check's result.
#[derive(Clone, Debug)]
pub struct CameraRun {
    /// Image size actually rendered.
    pub resolution: [u32; 2],
    /// Samples per pixel.
    pub spp: usize,
    /// Per bounce.
    pub checks: Vec<ImageCheck>,
}

/// Everything the command found.
#[derive(Clone, Debug)]
pub struct CrossCheckCommandReport {
    /// Per level, coarsest first.
    pub levels: Vec<LevelRun>,
    /// The camera check, when requested and the scene has a camera.
    pub camera: Option<CameraRun>,
    /// The overall outcome over every bounce of every level.
    pub outcome: Outcome,
    /// Bounces tested (pass or fail) over all levels.
    pub bounces_tested: usize,
    /// Bounces over all levels.
    pub bounces_total: usize,
    /// Fewest paths per patch that would make some untested comparison
    /// testable (NaN when none would: nothing beyond bounce 0).
    pub samples_to_test: f64,
}

impl CrossCheckCommandReport {
    /// Level 0's report with the overall outcome: the command's JSON body.
    pub fn report(&self) -> CrossCheckReport {
        let mut r = self.levels[0].report.clone();
        r.outcome = self.outcome;
        r.pass = self.outcome == Outcome::Pass;
        r
    }

    /// The `levels` array of the JSON.
    pub fn level_summaries(&self) -> Vec<LevelSummary> {
        self.levels
            .iter()
            .map(|l| LevelSummary {
                patches: l.patches,
                rel_diff_debiased: l
                    .report
                    .bounces
                    .iter()
                    .map(|b| b.rel_diff_debiased)
                    .collect(),
                outcome: l.report.outcome,
                pass: l.report.pass,
            })
            .collect()
    }

    /// The command's JSON (CONTRACT.md "Commands"), without its run
    /// record: level 0's report with the overall outcome, `levels`,
    /// `config`, `operator` (the backend of K, as `solve` records it),
    /// `hierarchical` (level 0's counts, that backend only) and `camera`
    /// when the camera check ran.
    pub fn to_json(&self, config: &CrossCheckConfig) -> serde_json::Result<serde_json::Value> {
        let mut v = serde_json::to_value(self.report())?;
        v["levels"] = serde_json::to_value(self.level_summaries())?;
        v["config"] = serde_json::to_value(config)?;
        v["operator"] = serde_json::to_value(self.levels[0].operator)?;
        if let Some(h) = &self.levels[0].hierarchical {
            v["hierarchical"] = serde_json::to_value(h)?;
        }
        if let Some(c) = &self.camera {
            v["camera"] = serde_json::to_value(&c.checks)?;
        }
        Ok(v)
    }

    /// Exit status (CONTRACT.md "Commands"): 0 pass, 1 fail, 3 untestable.
    pub fn exit_code(&self) -> i32 {
        self.report().exit_code()
    }
}

/// The flags of one cross-check (`crosscheck`, `calibrate`; the Python
/// bindings' keywords), unchecked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckFlags<'a> {
    /// `--mode`: `discrete` or `continuous`.
    pub mode: &'a str,
    /// `--samples`: paths per patch.
    pub samples: usize,
    /// `--bounces`: k = 0..=bounces compared (capped at [`MAX_BOUNCES`]).
    pub bounces: usize,
    /// `--alpha`: family-wise false-alarm rate, in (0, 1).
    pub alpha: f64,
    /// `--patches` (default 200).
    pub patches: Option<usize>,
    /// `--patch-size`.
    pub patch_size: Option<f64>,
    /// `--seed`.
    pub seed: u64,
    /// `--visibility-rays` (default 4096, the pilot of adaptive segments
    /// at the row noise `calibrate::check_row_noise(samples)`: the operator
    /// must be more accurate than the tracer it checks).
    pub visibility_rays: Option<usize>,
    /// `--exact-occluders`.
    pub exact_occluders: Option<usize>,
}

/// The cross-check's configuration from its flags (library defaults where
/// one is absent), or the error naming the flag; `note` receives the note
/// that `bounces` was capped, when it was.
pub fn crosscheck_config(
    flags: &CheckFlags,
    mut note: impl FnMut(&str),
) -> Result<CrossCheckConfig> {
    let d = CrossCheckConfig::default();
    if flags.samples < 2 {
        return Err(Error::config(
            "--samples",
            "must be at least 2 (a standard error needs two samples)",
        ));
    }
    let alpha = flags.alpha;
    if !(alpha > 0.0 && alpha < 1.0) {
        return Err(Error::config(
            "--alpha",
            format!("{alpha} is not in (0, 1)"),
        ));
    }
    let cap = MAX_BOUNCES;
    let bounces = if flags.bounces > cap {
        note(&format!(
            "--bounces {} capped at {cap}: beyond it Russian roulette leaves too few paths to test any comparison at a practical --samples, and each extra bin costs every path",
            flags.bounces
        ));
        cap
    } else {
        flags.bounces
    };
    let mut verdict = d.verdict;
    verdict.alpha = alpha;
    let mut operator = crate::run::operator_config(
        flags.seed,
        flags.visibility_rays,
        flags.exact_occluders,
        d.operator.visibility.rays,
    )?;
    operator.visibility.row_noise = crate::verify::calibrate::check_row_noise(flags.samples);
    operator.visibility.max_rays = d.operator.visibility.max_rays;
    Ok(CrossCheckConfig {
        mode: flags.mode.parse()?,
        samples: flags.samples,
        bounces,
        discretisation: crate::run::discretisation(flags.patches, flags.patch_size, 200)?,
        operator,
        tracer: crate::trace::TraceConfig::default(),
        verdict,
        seed: flags.seed,
        hierarchical: None,
    })
}

/// `--operator dense|hierarchical` and `--eps E` of crosscheck and
/// calibrate on a configuration from [`crosscheck_config`]: the hierarchical
/// operator is checked by its own discrete chain (docs/hierarchical.md
/// (H4)–(H8)); the continuous mode is refused, and so is `--eps` without
/// `--operator hierarchical`.
pub fn with_operator(
    mut cfg: CrossCheckConfig,
    operator: &str,
    eps: Option<f64>,
) -> Result<CrossCheckConfig> {
    match (operator, eps) {
        ("dense", None) => Ok(cfg),
        ("dense", Some(_)) => Err(Error::config(
            "--eps",
            "applies to the hierarchical operator only; add --operator hierarchical",
        )),
        ("hierarchical", eps) => {
            if cfg.mode != Mode::Discrete {
                return Err(Error::config(
                    "--mode",
                    "--operator hierarchical is checked by its discrete chain only: the continuous tracer's bounce 1 differs from the hierarchical K by the link approximation itself (not a bug), so a continuous check of it would fail by design; use --mode discrete",
                ));
            }
            cfg.hierarchical = Some(HierarchicalConfig {
                eps: eps.unwrap_or(DEFAULT_EPS),
            });
            crate::trace::hierarchical::check_trace_config(&cfg.trace_config())?;
            Ok(cfg)
        }
        (other, _) => Err(Error::config(
            "--operator",
            format!("unknown operator `{other}`; choose dense or hierarchical"),
        )),
    }
}

/// `cam` rescaled so that its shorter side has `resolution` pixels.
fn scaled_camera(cam: &Camera, resolution: u32) -> Camera {
    let mut cam = cam.clone();
    let s = resolution as f64 / cam.resolution[0].min(cam.resolution[1]) as f64;
    cam.resolution = cam
        .resolution
        .map(|r| ((r as f64 * s).round() as u32).max(1));
    cam
}

/// Level l's discretisation: 4ˡ × the patches (edges / 2ˡ).
fn refined(d: Discretisation, level: usize) -> Discretisation {
    match d {
        Discretisation::Count(n) => Discretisation::Count(n * 4usize.pow(level as u32)),
        Discretisation::Size(h) => Discretisation::Size(h / 2f64.powi(level as i32)),
    }
}

/// Runs the cross-check at every level (and the camera check at level 0);
/// `on_level` is called as each level finishes, so a caller can print as it
/// goes.
pub fn crosscheck_command(
    scene: &Scene,
    request: &CrossCheckRequest,
    progress: bool,
    mut on_level: impl FnMut(&LevelRun, Option<&CameraRun>),
) -> Result<CrossCheckCommandReport> {
    let cfg = &request.config;
    if request.camera.is_some() && !crate::operator::directional::all_diffuse(scene) {
        return Err(Error::config(
            "--camera",
            "the pixel-by-pixel check follows the diffuse discrete chain, which is not exact on non-diffuse surfaces (their chain runs over direction cells, docs/directional.md (D10)); drop --camera",
        ));
    }
    let mut levels = Vec::new();
    let mut camera = None;
    for level in 0..request.levels {
        let run = run_crosscheck(scene, cfg, refined(cfg.discretisation, level), progress)?;
        let mut report = run.report;
        let bounces_before_trim = report.bounces.len();
        report.trim_unreached();
        if level == 0 {
            if let (Some(req), Some(cam)) = (request.camera, &scene.camera) {
                let cam = scaled_camera(cam, req.resolution);
                let tracer = Tracer::new(scene, &run.prep.patches, cfg.trace_config());
                let (_, checks) = render_paired(&tracer, &cam, req.spp, &run.terms, progress);
                camera = Some(CameraRun {
                    resolution: cam.resolution,
                    spp: req.spp,
                    checks,
                });
            }
        }
        let l = LevelRun {
            patches: run.prep.patches.len(),
            mc_seconds: run.mc.seconds,
            bounces_before_trim,
            operator: run.prep.op.backend(),
            hierarchical: run.prep.op.hierarchical().map(|h| h.stats),
            report,
        };
        on_level(&l, if level == 0 { camera.as_ref() } else { None });
        levels.push(l);
    }
    let all: Vec<BounceCheck> = levels
        .iter()
        .flat_map(|l| l.report.bounces.iter().cloned())
        .collect();
    let bounces_tested = all
        .iter()
        .filter(|b| matches!(b.outcome, Outcome::Pass | Outcome::Fail))
        .count();
    Ok(CrossCheckCommandReport {
        outcome: overall(&all),
        bounces_tested,
        bounces_total: all.len(),
        samples_to_test: all
            .iter()
            .filter_map(|b| b.samples_to_test)
            .fold(f64::NAN, f64::min),
        levels,
        camera,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refined_levels_quadruple_the_patches_and_halve_the_edges() {
        assert_eq!(
            refined(Discretisation::Count(50), 2),
            Discretisation::Count(800)
        );
        assert_eq!(
            refined(Discretisation::Size(0.4), 1),
            Discretisation::Size(0.2)
        );
    }

    #[test]
    fn the_camera_keeps_its_aspect_ratio() {
        let cam = Camera {
            resolution: [300, 200],
            ..Camera::default()
        };
        assert_eq!(scaled_camera(&cam, 48).resolution, [72, 48]);
    }

    #[test]
    fn impossible_requests_name_their_flag() {
        let ok = CrossCheckRequest {
            config: CrossCheckConfig::default(),
            levels: 1,
            camera: Some(CameraRequest {
                resolution: 48,
                spp: 16,
            }),
        };
        assert!(ok.clone().checked().is_ok());
        let e = CrossCheckRequest {
            levels: 5,
            ..ok.clone()
        }
        .checked()
        .unwrap_err();
        assert!(e.to_string().contains("--levels"), "{e}");
        let mut cont = ok.clone();
        cont.config.mode = Mode::Continuous;
        assert!(cont.checked().unwrap_err().to_string().contains("--camera"));
        let zero = CrossCheckRequest {
            camera: Some(CameraRequest {
                resolution: 0,
                spp: 16,
            }),
            ..ok
        };
        let e = zero.checked().unwrap_err();
        assert!(e.to_string().contains("--camera-resolution"), "{e}");
    }
}
