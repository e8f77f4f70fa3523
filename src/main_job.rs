//! The main job (`neumann` with no arguments, `cargo run --release`): the
//! Cornell box solved bounce by bounce, as a library function.
//!
//! [`run_main_job`] computes everything once and returns a [`MainJobReport`]:
//! the bounce decomposition (the operator solved once by Neumann, DESIGN (4),
//! and the path tracer, [`crate::report::bounce_decomposition`]), the LU
//! reference, the per-bounce table (share of the energy, cumulative error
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
use crate::run::{prepare, solve_json, SolveJson};
use crate::scene::{load_scene, Scene};
use crate::solve::{bounce_terms_with_direct, solve_with_direct, SolveConfig, SolveReport, Solver};
use crate::stats::norms::{partial_sum_errors, rel_area_diff};
use crate::trace::probe::probe_patches;
use crate::trace::{Mode, TraceConfig, Tracer};
use crate::verify::{cross_check, CrossCheckReport, VerdictConfig};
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
    /// The LU reference.
    pub lu: SolveReport,
    /// Per bounce k = 0..=max_bounce.
    pub table: Vec<BounceRow>,
    /// ‖L_Neumann − L_LU‖/‖L_LU‖ (area-weighted L2).
    pub neumann_vs_lu: f64,
    /// The discrete cross-check.
    pub crosscheck: CrossCheckReport,
    /// Patches of the cross-check's operator.
    pub crosscheck_patches: usize,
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
    patches: usize,
    spectral_radius: f64,
    neumann_iterations: usize,
    neumann_vs_lu: f64,
    crosscheck_patches: usize,
    crosscheck_pass: bool,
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
    let lu = solve_with_direct(
        &prep.op,
        &prep.le,
        &prep.direct,
        &prep.spectral_radius,
        &SolveConfig {
            solver: Solver::Lu,
            bounces: 0,
            ..dcfg.solve_config()
        },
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
    // 3. The discrete cross-check (the operator with accurate visibility).
    let t_cc = Instant::now();
    let cc = &cfg.crosscheck;
    let cc_prep = prepare(
        &scene,
        Discretisation::Count(cc.patches),
        &cc.operator,
        Solver::Neumann,
        progress,
    )?;
    let k_cc = cc.trace.max_bounces;
    let cc_terms = bounce_terms_with_direct(&cc_prep.op, &cc_prep.le, &cc_prep.direct, k_cc);
    let mc = probe_patches(
        &Tracer::new(&scene, &cc_prep.patches, cc.trace),
        cc.samples,
        progress,
    );
    let checked: Vec<usize> = (0..=k_cc).collect();
    let crosscheck = cross_check(&cc_terms, &mc, cc.trace.mode, &cc.verdict, &checked);
    let t_cc = t_cc.elapsed().as_secs_f64();
    let mut timings = BTreeMap::new();
    timings.insert("form_factors".to_string(), prep.t_form_factors);
    timings.insert("solve".to_string(), report.seconds);
    timings.insert("lu".to_string(), lu.seconds);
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
        crosscheck_patches: cc_prep.patches.len(),
        timings,
        started,
        decomposition: d,
    })
}

impl MainJobReport {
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
                title: format!(
                    "Cornell box: convergence of Σ Kⁱ Le ({} patches)",
                    prep.patches.len()
                ),
                x_label: "terms n".into(),
                y_label: "‖Sₙ − L‖ / ‖L‖".into(),
                log_x: false,
                log_y: true,
            },
            &[
                Series::new(
                    "‖Sₙ − L_LU‖/‖L_LU‖ (area-weighted L2)",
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
            "neumann — the Cornell box, bounce by bounce",
            &self.sections(dir, &timings),
        )?;
        let settings = MainJobRecord {
            config: &self.config,
            operator_config: dcfg.operator_config(),
            solve_config: dcfg.solve_config(),
            trace_config: dcfg.trace_config(),
            summary: MainJobSummary {
                patches: prep.patches.len(),
                spectral_radius: rho,
                neumann_iterations: report.iterations,
                neumann_vs_lu: self.neumann_vs_lu,
                crosscheck_patches: self.crosscheck_patches,
                crosscheck_pass: cc.pass,
            },
        };
        let record = RunWithSettings {
            run: RunRecord::current(timings),
            settings,
        };
        write_json(&dir.join("run.json"), &record)
    }

    /// The sections of report.html (the PNGs are read from `dir`).
    fn sections(&self, dir: &Path, timings: &BTreeMap<String, f64>) -> Vec<Section> {
        let d = &self.decomposition;
        let prep = &d.prep;
        let cc = &self.crosscheck;
        let rho = prep.spectral_radius.max();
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
            Section::Text("What this is".into(), format!("The Cornell box (Mitsuba 3's <code>cornell_box()</code>) cut into {} patches; K = R∘T built explicitly (ρ(K) = {rho:.4}); the Neumann series Σ Kᵏ Le summed term by term and each term rendered from the operator and from the path tracer ({} spp, {:.2} M paths/s) side by side. Neumann to convergence agrees with LU to {:.1e}.", prep.patches.len(), self.config.decomposition.spp, d.paths_per_s / 1e6, self.neumann_vs_lu)),
            Section::Image("Bounce decomposition (each row exposed so the operator's mean is mid-grey)".into(), dir.join("contact_sheet.png")),
            Section::Table("Energy per bounce".into(), vec!["k".into(), "share (operator)".into(), "share (path tracer)".into(), "‖Σ_{k≤n} Lₖ − L‖/‖L‖".into()], table),
            Section::Image("Convergence of Σ Kⁱ Le".into(), dir.join("convergence.png")),
            Section::Table(format!("Discrete cross-check: {} patches × {samples} paths, α = {alpha} — verdict {}", self.crosscheck_patches, if cc.pass { "PASS" } else { "FAIL" }), vec!["k".into(), "χ²".into(), "dof".into(), "p".into(), "max |z|".into(), "|z| > 3".into(), "untestable".into(), "verdict".into()], cc_rows),
            Section::Text("Verdict".into(), format!("The path tracer's discrete chain estimates (Kᵏ Le)ᵢ exactly; the comparison per patch, channel and bounce {verdict}.")),
            Section::Table("Timings".into(), vec!["stage".into(), "wall time".into()], timing_rows),
        ]
    }
}
