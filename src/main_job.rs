//! The main job (`neumann` with no arguments, `cargo run --release`): the
//! Cornell box solved bounce by bounce, as a library function. `neumann
//! --scene NAME|FILE` runs it on another scene with a camera, e.g. the
//! glossy Cornell box (`cornell-glossy`), whose operator is the directional
//! backend over (patch, direction bin) cells (docs/directional.md).
//!
//! [`run_main_job`] computes everything once and returns a [`MainJobReport`]:
//! the bounce decomposition (the operator solved once by Neumann, DESIGN (4),
//! and the path tracer, [`crate::report::bounce_decomposition`]), the LU
//! reference (a Gauss–Seidel solve converged far below Neumann's tolerance
//! when the unknowns exceed [`MainJobConfig::lu_max_unknowns`]: the cells
//! of the glossy box), the per-bounce table (share of the energy, cumulative error
//! ‖Sₙ − L_LU‖/‖L_LU‖ of DESIGN (5)), and the discrete cross-check of
//! DESIGN (6). [`MainJobReport::write`] writes the files README lists —
//! report.html, contact_sheet.png, convergence.{svg,png}, crosscheck.json,
//! solve.json, bounce_table.json, bounce_k.exr, total.exr, preview.png and
//! run.json, the run record with the resolved configuration.

use crate::error::Result;
use crate::operator::OperatorConfig;
use crate::output::{create_dir, write_json, ExrMeta, RunRecord, RunWithSettings};
use crate::patches::Discretisation;
use crate::plot::{line_chart, Axes, Series};
use crate::radiance::Rgb;
use crate::report::{
    bounce_decomposition, write_camera_views, write_contact_sheet, write_report_html,
    Decomposition, DecompositionConfig, Section,
};
use crate::run::{solve_json, SolveJson};
use crate::scene::{load_scene, Scene};
use crate::solve::{solve_with_direct, SolveConfig, SolveReport, Solver};
use crate::stats::norms::{partial_sum_errors, rel_area_diff};
use crate::trace::{Mode, TraceConfig};
use crate::verify::calibrate::{crosscheck_prepared, prepare_for_check, CrossCheckConfig};
use crate::verify::{CrossCheckReport, VerdictConfig};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// The discrete cross-check of the main job.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MainCrossCheckConfig {
    /// Approximate patch count of its operator (typical 100–500: the probe
    /// costs `samples` paths per patch).
    pub patches: usize,
    /// Its operator: accurate visibility (4096 shadow segments per partly
    /// visible pair), because the operator must be exact to far below the
    /// Monte Carlo error it is compared with.
    pub operator: OperatorConfig,
    /// Paths per patch (32000: enough contributing paths for the z-test's
    /// normal approximation up to k = 5 in the Cornell box, measured on
    /// 2026-12-12).
    pub samples: usize,
    /// The verdict's settings (family-wise α and its testability rules).
    pub verdict: VerdictConfig,
    /// The tracer: discrete chain, bounces k = 0..=max_bounces compared.
    pub trace: TraceConfig,
}

impl MainCrossCheckConfig {
    /// The same check as `neumann crosscheck`'s configuration (the operator
    /// keeps its own seed, the paths the tracer's).
    pub fn check_config(&self) -> CrossCheckConfig {
        CrossCheckConfig {
            mode: self.trace.mode,
            samples: self.samples,
            bounces: self.trace.max_bounces,
            discretisation: Discretisation::Count(self.patches),
            operator: self.operator,
            tracer: self.trace,
            verdict: self.verdict,
            seed: self.trace.seed,
            hierarchical: None,
        }
    }
}

/// Everything that decides the main job's results, recorded in run.json.
#[derive(Clone, Debug, serde::Serialize)]
pub struct MainJobConfig {
    /// Built-in scene name or scene file.
    pub scene: String,
    /// The bounce decomposition (patches, terms, image size, spp, seed).
    pub decomposition: DecompositionConfig,
    /// Terms written as camera views, bounce_k.exr for k = 0..=camera_bounces;
    /// the contact sheet shows the same rows and the last term.
    pub camera_bounces: usize,
    /// The discrete cross-check.
    pub crosscheck: MainCrossCheckConfig,
    /// The reference column is LU of I − K when the operator has at most
    /// this many unknowns (patches, or cells of the directional operator);
    /// above it, a Gauss–Seidel solve to `reference_tol`. LU costs ~N³
    /// (≈ 1 s at 4,000 unknowns on 2 cores, README "Measured figures"), so
    /// the 10,380 cells of the glossy box at 1,000 patches would take ~20×
    /// that; Gauss–Seidel over cells costs a few applications of K.
    pub lu_max_unknowns: usize,
    /// Residual ‖Le + K x − x‖/‖Le‖ of the Gauss–Seidel reference: 100×
    /// below Neumann's 1e-10, so the reference's own error does not show in
    /// the table's cumulative errors (≥ 1e-10).
    pub reference_tol: f64,
}

impl MainJobConfig {
    /// The defaults on another scene (built-in name or file).
    pub fn for_scene(scene: &str) -> Self {
        MainJobConfig {
            scene: scene.into(),
            ..Default::default()
        }
    }
}

impl Default for MainJobConfig {
    fn default() -> Self {
        let mut operator = OperatorConfig::default();
        operator.visibility.rays = 4096;
        MainJobConfig {
            scene: "cornell".into(),
            decomposition: DecompositionConfig::main_job(),
            camera_bounces: 8,
            crosscheck: MainCrossCheckConfig {
                patches: 200,
                operator,
                samples: 32000,
                verdict: VerdictConfig::default(),
                trace: TraceConfig {
                    mode: Mode::Discrete,
                    max_bounces: 5,
                    seed: 1,
                    ..Default::default()
                },
            },
            lu_max_unknowns: 4000,
            reference_tol: 1e-12,
        }
    }
}

/// One row of the per-bounce table (bounce_table.json; fields in the
/// file's alphabetical order).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BounceRow {
    /// k.
    pub bounce: usize,
    /// ‖Sₖ − L_LU‖/‖L_LU‖ (area-weighted L2), Sₖ = Σ_{j≤k} Lⱼ.
    pub cumulative_error: f64,
    /// Φ(Lₖ)/Φ(L_LU), power Φ = Σᵢ Aᵢ Σ_c Lᵢ,c.
    pub energy_share: f64,
    /// The path tracer's share (image mean of Lₖ over the total's).
    pub path_tracer_share: Option<f64>,
}

/// What the main job computed; [`MainJobReport::write`] writes it.
pub struct MainJobReport {
    /// The configuration used.
    pub config: MainJobConfig,
    /// The scene.
    pub scene: Scene,
    /// The decomposition, with the one Neumann solve in `decomposition.solve`.
    pub decomposition: Decomposition,
    /// solve.json: the contract's JSON of that solve.
    pub solve_json: SolveJson,
    /// The reference solve: LU, or Gauss–Seidel to `reference_tol` above
    /// `lu_max_unknowns` (`lu.solver` says which).
    pub lu: SolveReport,
    /// Per bounce k = 0..=max_bounce.
    pub table: Vec<BounceRow>,
    /// ‖L_Neumann − L_LU‖/‖L_LU‖ (area-weighted L2).
    pub neumann_vs_lu: f64,
    /// The discrete cross-check.
    pub crosscheck: CrossCheckReport,
    /// Patches of the cross-check's operator.
    pub crosscheck_patches: usize,
    /// The directional operator's size and bins (None: all diffuse).
    pub directional: Option<DirectionalSummary>,
    /// Wall time per stage, seconds (`total` is added when written).
    pub timings: BTreeMap<String, f64>,
    started: Instant,
}

/// The settings in run.json of the main job, beside the run record: the
/// resolved configuration (each stage's operator, solve and tracer settings)
/// and the headline numbers.
#[derive(serde::Serialize)]
struct MainJobRecord<'a> {
    config: &'a MainJobConfig,
    operator_config: OperatorConfig,
    solve_config: SolveConfig,
    trace_config: TraceConfig,
    summary: MainJobSummary,
}

/// The headline numbers in run.json.
#[derive(serde::Serialize)]
struct MainJobSummary {
    scene: String,
    patches: usize,
    spectral_radius: f64,
    neumann_iterations: usize,
    /// ‖L_Neumann − L_ref‖/‖L_ref‖ with L_ref the reference below (LU
    /// unless `reference_solver` says otherwise).
    neumann_vs_lu: f64,
    /// "lu", or "gauss-seidel" above `config.lu_max_unknowns`.
    reference_solver: Solver,
    /// The reference's residual ‖Le + K x − x‖/‖Le‖.
    reference_residual: f64,
    crosscheck_patches: usize,
    crosscheck_pass: bool,
    /// The directional operator (absent for an all-diffuse scene).
    #[serde(skip_serializing_if = "Option::is_none")]
    directional: Option<DirectionalSummary>,
}

/// The directional operator in run.json: its size and bins per material.
#[derive(Clone, Debug, serde::Serialize)]
pub struct DirectionalSummary {
    /// Unknowns (cells) of the decomposition's operator.
    pub cells: usize,
    /// Bins per hemisphere M of each binned material (glass: 2M cells).
    pub bins: BTreeMap<String, usize>,
    /// Cells of planar mirrors.
    pub mirror_cells: usize,
    /// Cells of the cross-check's operator.
    pub crosscheck_cells: usize,
}

/// Runs the main job (see the module docs); `progress` shows progress bars
/// on a terminal.
pub fn run_main_job(cfg: &MainJobConfig, progress: bool) -> Result<MainJobReport> {
    let started = Instant::now();
    let scene = load_scene(&cfg.scene, &[], false)?;
    // 1. Operator and path tracer, bounce by bounce (the one solve).
    let dcfg = &cfg.decomposition;
    let d = bounce_decomposition(&scene, dcfg, progress)?;
    let prep = &d.prep;
    let report = &d.solve;
    let solve_json = solve_json(
        &scene,
        prep,
        report,
        &dcfg.solve_config(),
        &dcfg.operator_config(),
    );
    let reference = if prep.op.len() <= cfg.lu_max_unknowns {
        SolveConfig {
            solver: Solver::Lu,
            bounces: 0,
            ..dcfg.solve_config()
        }
    } else {
        SolveConfig {
            solver: Solver::GaussSeidel,
            bounces: 0,
            tol: cfg.reference_tol,
            ..dcfg.solve_config()
        }
    };
    let lu = solve_with_direct(
        &prep.op,
        &prep.le,
        &prep.direct,
        &prep.spectral_radius,
        &reference,
    )?;
    // 2. The table: share of energy (power Φ = Σ Aᵢ Lᵢ over channels) and
    // the cumulative error ‖Sₙ − L_LU‖/‖L_LU‖ (area-weighted L2).
    let area = prep.op.areas();
    let power = |x: &[Rgb]| {
        x.iter()
            .zip(area)
            .map(|(v, a)| a * (v[0] + v[1] + v[2]))
            .sum::<f64>()
    };
    let p_total = power(&lu.total);
    let errors = partial_sum_errors(area, &report.bounces, &lu.total);
    let table: Vec<BounceRow> = report
        .bounces
        .iter()
        .zip(errors)
        .enumerate()
        .map(|(k, (term, cumulative_error))| BounceRow {
            bounce: k,
            cumulative_error,
            energy_share: power(term) / p_total,
            path_tracer_share: d.pt_share.get(k).copied(),
        })
        .collect();
    let neumann_vs_lu = rel_area_diff(area, &report.total, &lu.total);
    // 3. The discrete cross-check (the operator with accurate visibility;
    // over cells, the chain of docs/directional.md (D10), per patch).
    let t_cc = Instant::now();
    let cc = &cfg.crosscheck;
    let cc_cfg = cc.check_config();
    let cc_prep = prepare_for_check(
        &scene,
        cc_cfg.mode,
        cc_cfg.discretisation,
        &cc.operator,
        progress,
    )?;
    let cc_cells = cc_prep.op.cells().map(|c| c.len());
    let cc_run = crosscheck_prepared(&scene, &cc_cfg, cc_prep, progress)?;
    let crosscheck = cc_run.report;
    let t_cc = t_cc.elapsed().as_secs_f64();
    let directional = prep.op.cells().map(|c| DirectionalSummary {
        cells: c.len(),
        bins: c.layout.bins_by_material(&scene, &prep.patches),
        mirror_cells: c.layout.mirror_cells(),
        crosscheck_cells: cc_cells.unwrap_or(0),
    });
    let mut timings = BTreeMap::new();
    timings.insert("form_factors".to_string(), prep.t_form_factors);
    timings.insert("solve".to_string(), report.seconds);
    timings.insert(
        if lu.solver == Solver::Lu {
            "lu"
        } else {
            "reference"
        }
        .to_string(),
        lu.seconds,
    );
    timings.insert("render".to_string(), d.seconds[2]);
    timings.insert("crosscheck".to_string(), t_cc);
    Ok(MainJobReport {
        config: cfg.clone(),
        scene,
        solve_json,
        lu,
        table,
        neumann_vs_lu,
        crosscheck,
        crosscheck_patches: cc_run.prep.patches.len(),
        directional,
        timings,
        started,
        decomposition: d,
    })
}

impl MainJobReport {
    /// The scene as titles name it: "Cornell box" for the built-in
    /// `cornell`, "glossy Cornell box" for `cornell-glossy`, else its source.
    pub fn scene_title(&self) -> String {
        match self.config.scene.as_str() {
            "cornell" => "Cornell box".into(),
            "cornell-glossy" => "glossy Cornell box".into(),
            _ => self.scene.source.clone(),
        }
    }

    /// The reference column's name: "LU", or "Gauss–Seidel" above
    /// `lu_max_unknowns`.
    pub fn reference_name(&self) -> &'static str {
        if self.lu.solver == Solver::Lu {
            "LU"
        } else {
            "Gauss–Seidel"
        }
    }

    /// The partial-sum errors ‖Sₙ − L_LU‖/‖L_LU‖, n = 0..=max_bounce.
    pub fn errors(&self) -> Vec<f64> {
        self.table.iter().map(|r| r.cumulative_error).collect()
    }

    /// Writes every file of the main job to `dir` (created if missing).
    pub fn write(&self, dir: &Path) -> Result<()> {
        create_dir(dir)?;
        let d = &self.decomposition;
        let prep = &d.prep;
        let report = &d.solve;
        let k_max = self.config.decomposition.max_bounce;
        let k_cam = self.config.camera_bounces;
        write_json(&dir.join("solve.json"), &self.solve_json)?;
        write_json(&dir.join("bounce_table.json"), &self.table)?;
        let dcfg = &self.config.decomposition;
        let meta = ExrMeta::operator(
            &self.scene,
            &dcfg.operator_config(),
            dcfg.solve_config().solver,
            k_max,
        )
        .with("patches", prep.patches.len());
        write_camera_views(
            &self.scene,
            prep,
            &report.bounces[..=k_cam.min(k_max)],
            &report.total,
            dir,
            &meta,
        )?;
        // Figures: the contact sheet and the convergence of Σ Kⁱ Le.
        let sheet_rows: Vec<usize> = (0..=k_cam).chain(std::iter::once(k_max)).collect();
        write_contact_sheet(&dir.join("contact_sheet.png"), d, &sheet_rows)?;
        let rho = prep.spectral_radius.max();
        let errors = self.errors();
        line_chart(
            &dir.join("convergence"),
            &Axes {
                title: match &self.directional {
                    None => format!(
                        "{}: convergence of Σ Kⁱ Le ({} patches)",
                        self.scene_title(),
                        prep.patches.len()
                    ),
                    Some(d) => format!(
                        "{}: convergence of Σ Kⁱ Le ({} patches, {} cells)",
                        self.scene_title(),
                        prep.patches.len(),
                        d.cells
                    ),
                },
                x_label: "terms n".into(),
                y_label: "‖Sₙ − L‖ / ‖L‖".into(),
                log_x: false,
                log_y: true,
            },
            &[
                Series::new(
                    if self.lu.solver == Solver::Lu {
                        "‖Sₙ − L_LU‖/‖L_LU‖ (area-weighted L2)".to_string()
                    } else {
                        format!(
                            "‖Sₙ − L_ref‖/‖L_ref‖ (measure-weighted L2; L_ref: {})",
                            self.reference_name()
                        )
                    },
                    errors
                        .iter()
                        .enumerate()
                        .map(|(n, &e)| (n as f64, e))
                        .collect(),
                ),
                Series::reference(
                    format!("ρ(K)ⁿ⁺¹ · c, ρ(K) = {rho:.4}"),
                    (0..errors.len())
                        .map(|n| (n as f64, errors[0] * rho.powi(n as i32)))
                        .collect(),
                ),
            ],
        )?;
        let cc = &self.crosscheck;
        write_json(&dir.join("crosscheck.json"), cc)?;
        // The report page.
        let mut timings = self.timings.clone();
        timings.insert("total".to_string(), self.started.elapsed().as_secs_f64());
        write_report_html(
            &dir.join("report.html"),
            &format!("neumann — the {}, bounce by bounce", self.scene_title()),
            &self.sections(dir, &timings),
        )?;
        let settings = MainJobRecord {
            config: &self.config,
            operator_config: dcfg.operator_config(),
            solve_config: dcfg.solve_config(),
            trace_config: dcfg.trace_config(),
            summary: MainJobSummary {
                scene: self.scene.source.clone(),
                patches: prep.patches.len(),
                spectral_radius: rho,
                neumann_iterations: report.iterations,
                neumann_vs_lu: self.neumann_vs_lu,
                reference_solver: self.lu.solver,
                reference_residual: self.lu.residual_history.last().copied().unwrap_or(f64::NAN),
                crosscheck_patches: self.crosscheck_patches,
                crosscheck_pass: cc.pass,
                directional: self.directional.clone(),
            },
        };
        let record = RunWithSettings {
            run: RunRecord::current(timings),
            settings,
        };
        write_json(&dir.join("run.json"), &record)
    }

    /// The first paragraph of report.html: the scene, the operator, the
    /// reference, and for the directional operator what the page cannot show.
    fn what_this_is(&self) -> String {
        let d = &self.decomposition;
        let prep = &d.prep;
        let rho = prep.spectral_radius.max();
        let reference = if self.lu.solver == Solver::Lu {
            format!(
                "Neumann to convergence agrees with LU to {:.1e}.",
                self.neumann_vs_lu
            )
        } else {
            format!(
                "The reference L is a Gauss–Seidel solve to residual {:.1e} (LU of {} unknowns is above the main job's limit of {}: its N³ cost would dominate the run); Neumann to convergence agrees with it to {:.1e}.",
                self.lu.residual_history.last().copied().unwrap_or(f64::NAN),
                prep.op.len(),
                self.config.lu_max_unknowns,
                self.neumann_vs_lu
            )
        };
        let common = format!(
            "K = R∘T built explicitly (ρ(K) = {rho:.4}); the Neumann series Σ Kᵏ Le summed term by term and each term rendered from the operator and from the path tracer ({} spp, {:.2} M paths/s) side by side. {reference}",
            self.config.decomposition.spp,
            d.paths_per_s / 1e6
        );
        match &self.directional {
            None if self.config.scene == "cornell" => format!(
                "The Cornell box (Mitsuba 3's <code>cornell_box()</code>) cut into {} patches; {common}",
                prep.patches.len()
            ),
            None => format!("{} cut into {} patches; {common}", self.scene.source, prep.patches.len()),
            Some(dir) => {
                let bins: Vec<String> = dir.bins.iter().map(|(m, b)| format!("{m} {b}")).collect();
                let what = if self.config.scene == "cornell-glossy" {
                    "The glossy Cornell box (<code>cornell-glossy</code>, scenes/cornell_materials.toml: rough gold large box, glass small box, plastic floor, silver mirror panel)".to_string()
                } else {
                    self.scene.source.clone()
                };
                format!(
                    "{what} cut into {} patches. Some surfaces are not diffuse, so K is the directional operator over (patch, direction bin) cells (docs/directional.md): {} cells, bins per hemisphere {} (glass: both hemispheres), {} mirror cells; {common} <br>What this page cannot show for a non-diffuse scene: the operator's images look each pixel's cell up by the direction to the eye, so reflections are blurred by the bins (M per material above) where the path tracer's are sharp — the difference is the bins' discretisation error, measured by e10_directional, not a verdict; the continuous-mode cross-check is refused on non-diffuse surfaces for the same reason, so the verdict below is the discrete chain's, which is exact for the binned operator; the energy shares and errors are weighted by the cells' measure μ = cos θ dω dA.",
                    prep.patches.len(),
                    dir.cells,
                    bins.join(", "),
                    dir.mirror_cells,
                )
            }
        }
    }

    /// The sections of report.html (the PNGs are read from `dir`).
    fn sections(&self, dir: &Path, timings: &BTreeMap<String, f64>) -> Vec<Section> {
        let cc = &self.crosscheck;
        let verdict = if cc.pass {
            "<span class=\"pass\">PASS</span>"
        } else {
            "<span class=\"fail\">FAIL</span>"
        };
        let table = self
            .table
            .iter()
            .map(|r| {
                vec![
                    r.bounce.to_string(),
                    format!("{:.4}%", 100.0 * r.energy_share),
                    format!("{:.4}%", 100.0 * r.path_tracer_share.unwrap_or(0.0)),
                    format!("{:.3e}", r.cumulative_error),
                ]
            })
            .collect();
        let cc_rows = cc
            .bounces
            .iter()
            .map(|b| {
                vec![
                    b.k.to_string(),
                    format!("{:.2}", b.chi2),
                    b.dof.to_string(),
                    b.p_value.map_or("-".into(), |p| format!("{p:.4}")),
                    format!("{:.3}", b.max_abs_z),
                    format!("{:.3}%", 100.0 * b.frac_z_above_3),
                    b.untestable.to_string(),
                    b.outcome.label().into(),
                ]
            })
            .collect();
        let timing_rows = timings
            .iter()
            .map(|(k, v)| vec![k.clone(), format!("{v:.2} s")])
            .collect();
        let samples = self.config.crosscheck.samples;
        let alpha = self.config.crosscheck.verdict.alpha;
        vec![
            Section::Text("What this is".into(), self.what_this_is()),
            Section::Image("Bounce decomposition (each row exposed so the operator's mean is mid-grey)".into(), dir.join("contact_sheet.png")),
            Section::Table("Energy per bounce".into(), vec!["k".into(), "share (operator)".into(), "share (path tracer)".into(), format!("‖Σ_{{k≤n}} Lₖ − L‖/‖L‖ (L: {})", self.reference_name())], table),
            Section::Image("Convergence of Σ Kⁱ Le".into(), dir.join("convergence.png")),
            Section::Table(format!("Discrete cross-check: {} patches × {samples} paths, α = {alpha} — verdict {}", self.crosscheck_patches, if cc.pass { "PASS" } else { "FAIL" }), vec!["k".into(), "χ²".into(), "dof".into(), "p".into(), "max |z|".into(), "|z| > 3".into(), "untestable".into(), "verdict".into()], cc_rows),
            Section::Text("Verdict".into(), match &self.directional {
                None => format!("The path tracer's discrete chain estimates (Kᵏ Le)ᵢ exactly; the comparison per patch, channel and bounce {verdict}."),
                Some(d) => format!("The path tracer's discrete chain over cells (docs/directional.md (D10)) estimates (Kᵏ Le) exactly for the directional operator ({} cells at {} patches), compared per patch as each patch's front-hemisphere average of its cells (D8): per patch, channel and bounce {verdict}.", d.crosscheck_cells, self.crosscheck_patches),
            }),
            Section::Table("Timings".into(), vec!["stage".into(), "wall time".into()], timing_rows),
        ]
    }
}
