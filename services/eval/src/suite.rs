//! An evaluation suite: several policies, each one or more trained files (the same recipe with
//! different training seeds), and the baselines (each model family's open-loop replay, and
//! hold), run over the same trials (seeds) at each angle, summarised per policy as the mean and
//! spread of success over its files. [`Report`] is what `bilateral eval` writes as JSON;
//! [`markdown`] the table beside the paper's numbers.

use crate::conditions::Conditions;
use crate::trial::{run_trial, Pilot, TrialOutcome, TrialSettings, EXCURSION_M};
use inference::{PolicyRunner, StepError};
use onnx_policy::{OrtPolicy, RuntimeError};
use serde::Serialize;
use shared::config::{Config, EdgeKind};
use std::path::{Path, PathBuf};

/// Why a suite could not run.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// A model would not load.
    #[error("cannot load {}: {source}", path.display())]
    Load {
        /// The file.
        path: PathBuf,
        /// Why.
        source: Box<RuntimeError>,
    },
    /// A policy step failed.
    #[error("{}: {source}", path.display())]
    Step {
        /// The file.
        path: PathBuf,
        /// Why.
        source: Box<StepError>,
    },
    /// A trial elsewhere (through the real processes) could not run.
    #[error("{} at {angle} deg, seed {seed}: {reason}", path.display())]
    Elsewhere {
        /// The file.
        path: PathBuf,
        /// The nominal inclination (deg).
        angle: f64,
        /// The trial's seed.
        seed: u64,
        /// Why (the runner's error, with its causes).
        reason: TrialError,
    },
    /// A baseline (replay, hold) was asked of a runner that runs model files only.
    #[error("{0}: baselines run in virtual time only")]
    BaselineElsewhere(String),
}

/// Who runs a model's trial, if not virtual time: the real processes in real time
/// (`bilateral eval --through-processes`). It gets the same world as the virtual-time trial
/// ([`crate::conditions::draw`]), and answers with the same measures.
pub trait TrialRunner {
    /// Runs the trial of `model` at nominal inclination `angle_deg` with `seed` on `base`.
    fn run(
        &mut self,
        base: &Config,
        model: &Path,
        angle_deg: f64,
        seed: u64,
        settings: &TrialSettings,
    ) -> Result<TrialOutcome, TrialError>;
}

/// Why a [`TrialRunner`] could not run a trial: its own error, boxed (the runner lives in
/// another crate).
pub type TrialError = Box<dyn std::error::Error + Send + Sync>;

/// What a policy under evaluation is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyKind {
    /// Trained models.
    Model,
    /// The models with their input frozen at the start.
    Replay,
    /// Safe hold throughout.
    Hold,
}

/// One model file.
#[derive(Debug, Clone, Serialize)]
pub struct FileInfo {
    /// The file as given.
    pub path: String,
    /// Its identity (first 8 bytes of its SHA-256, hex).
    pub model_hash: String,
}

/// A policy: a family of model files, their replay, or hold.
#[derive(Debug, Clone)]
pub struct Policy {
    /// Its name in tables, e.g. `model2` or `replay model2`.
    pub label: String,
    /// Model, replay or hold.
    pub kind: PolicyKind,
    /// 1 or 2 (none for hold).
    pub model_kind: Option<u32>,
    /// The files (empty for hold).
    pub files: Vec<PathBuf>,
}

/// The family a model file belongs to: its file stem without a trailing `-seedN`.
pub fn family(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map_or("model".into(), |s| s.to_string_lossy().into_owned());
    match stem.rsplit_once("-seed") {
        Some((head, n)) if !n.is_empty() && n.chars().all(|c| c.is_ascii_digit()) => head.into(),
        _ => stem,
    }
}

/// The policies for `files` (grouped into families in order of first appearance), and, with
/// `baselines`, each family's replay and hold.
pub fn policies(
    files: &[PathBuf],
    baselines: bool,
    library: Option<&Path>,
) -> Result<Vec<Policy>, SuiteError> {
    let mut out: Vec<Policy> = Vec::new();
    for f in files {
        let kind = OrtPolicy::open(f, library)
            .map_err(|source| SuiteError::Load {
                path: f.clone(),
                source: Box::new(source),
            })?
            .metadata()
            .model_kind;
        let label = family(f);
        match out.iter_mut().find(|p| p.label == label) {
            Some(p) => p.files.push(f.clone()),
            None => out.push(Policy {
                label,
                kind: PolicyKind::Model,
                model_kind: Some(kind),
                files: vec![f.clone()],
            }),
        }
    }
    if baselines {
        let replays: Vec<Policy> = out
            .iter()
            .filter(|p| !p.label.contains("position"))
            .map(|p| Policy {
                label: format!("replay {}", p.label),
                kind: PolicyKind::Replay,
                ..p.clone()
            })
            .collect();
        out.extend(replays);
        out.push(Policy {
            label: "hold".into(),
            kind: PolicyKind::Hold,
            model_kind: None,
            files: Vec::new(),
        });
    }
    Ok(out)
}

/// What to run.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The policies.
    pub policies: Vec<Policy>,
    /// Nominal ruler inclinations (deg); one entry (ignored) for the protractor.
    pub angles: Vec<f64>,
    /// Trials per angle and file; trial i uses seed `first_seed + i` for every policy.
    pub trials: u64,
    /// Seed of the first trial.
    pub first_seed: u64,
    /// Trial length and conditions.
    pub settings: TrialSettings,
}

/// One file's trials at one angle.
#[derive(Debug, Clone, Serialize)]
pub struct FileRow {
    /// Index into the policy's `files` (0 for hold).
    pub file: usize,
    /// Trials that reached the success length.
    pub successes: usize,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Trials that succeeded cleanly ([`TrialOutcome::clean`]).
    pub clean: usize,
    /// `clean / trials`.
    pub clean_rate: f64,
    /// Mean drawn length (mm).
    pub mean_drawn_mm: f64,
    /// Every trial.
    pub trials: Vec<TrialOutcome>,
}

/// One policy at one angle.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Nominal inclination (deg); none on the protractor.
    pub angle_deg: Option<f64>,
    /// One entry per file.
    pub per_file: Vec<FileRow>,
    /// Mean success rate over the files.
    pub success_rate: f64,
    /// Lowest and highest success rate over the files.
    pub success_range: [f64; 2],
    /// Standard deviation of the success rate over the files (0 for one file).
    pub success_std: f64,
    /// Mean clean-success rate over the files.
    pub clean_rate: f64,
    /// Lowest and highest clean-success rate over the files.
    pub clean_range: [f64; 2],
    /// Mean drawn length over every trial (mm).
    pub mean_drawn_mm: f64,
    /// On the protractor: mean degrees of arc followed, and the share of trials with 60 or more.
    pub arc: Option<ArcSummary>,
    /// After the line, over the trials that drew anything: the largest tip distance from the
    /// edge (mm) and the largest length of stray marks (mm).
    pub after_line_max_distance_mm: Option<f64>,
    /// See `after_line_max_distance_mm`.
    pub after_line_max_stray_mm: Option<f64>,
    /// Trials whose tip went more than 10 mm from the edge after the line.
    pub after_line_excursions: usize,
    /// Trials with any stray mark after the line.
    pub after_line_stray_trials: usize,
    /// Trials the safety envelope stopped.
    pub safety_stopped_trials: usize,
    /// The paper's success rate for this model at this angle (Sec. IV-D), if it reports one.
    pub paper_success_rate: Option<f64>,
}

/// Arc followed on the protractor.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ArcSummary {
    /// Mean degrees of arc per trial.
    pub mean_deg: f64,
    /// Fewest degrees in a trial.
    pub min_deg: f64,
    /// Share of trials with at least 60 degrees.
    pub share_60_deg: f64,
}

/// One policy's results.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyReport {
    /// Its name.
    pub label: String,
    /// Model, replay or hold.
    pub kind: PolicyKind,
    /// 1 or 2.
    pub model_kind: Option<u32>,
    /// The files.
    pub files: Vec<FileInfo>,
    /// One row per angle.
    pub rows: Vec<Row>,
}

/// Everything `bilateral eval` writes as JSON.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The trials ran through the real processes in real time, not in virtual time.
    pub through_processes: bool,
    /// The conditions, with every range.
    pub conditions: Conditions,
    /// `ruler` or `protractor`.
    pub edge: &'static str,
    /// Trial length (s).
    pub seconds: f64,
    /// Trials per angle and file.
    pub trials: u64,
    /// Seed of the first trial.
    pub first_seed: u64,
    /// The trials' set: `dev` (seeds from [`DEV_FIRST_SEED`]), `test` (held out, from
    /// [`TEST_FIRST_SEED`]) or `custom`.
    pub trial_set: &'static str,
    /// Success length (mm).
    pub success_length_mm: f64,
    /// The pencil must be within this of the edge's face for its trace to count (mm).
    pub edge_contact_mm: f64,
    /// Marks farther than this from the edge are stray (mm).
    pub stray_beyond_mm: f64,
    /// A baseline fails at an angle when its success rate is at most this.
    pub baseline_fails_at_most: f64,
    /// Every policy.
    pub policies: Vec<PolicyReport>,
}

/// The first seed of the development trials: the committed tables of the first rounds were
/// made on them, and models were retrained after seeing them.
pub const DEV_FIRST_SEED: u64 = 1000;
/// The first seed of the held-out test trials (chosen once, 21 Dec 2026): results are reported
/// on them beside the development set's, and nothing is ever tuned on them.
pub const TEST_FIRST_SEED: u64 = 50_000;

/// Which trials a first seed names: `dev`, `test` or `custom`.
pub fn trial_set(first_seed: u64) -> &'static str {
    match first_seed {
        DEV_FIRST_SEED => "dev",
        TEST_FIRST_SEED => "test",
        _ => "custom",
    }
}

/// A baseline "fails" at an angle at or below this success rate.
pub const BASELINE_FAILS_AT_MOST: f64 = 0.2;

/// The paper's success rates (Sec. IV-D, 20 trials each).
pub fn paper_rate(kind: u32, angle: f64) -> Option<f64> {
    let table = [
        (1, 15.0, 0.90),
        (1, 45.0, 0.65),
        (2, 15.0, 0.75),
        (2, 45.0, 0.70),
    ];
    table
        .iter()
        .find(|(k, a, _)| *k == kind && *a == angle)
        .map(|(_, _, rate)| *rate)
}

/// Runs `plan` on `base` (its world's edge says ruler or protractor) in virtual time, or the
/// models' trials `through` another runner (baselines are refused there); `progress` is called
/// after each policy, file and angle.
pub fn run(
    base: &Config,
    plan: &Plan,
    library: Option<&Path>,
    mut through: Option<&mut dyn TrialRunner>,
    mut progress: impl FnMut(&str, usize, Option<f64>, &FileRow),
) -> Result<Report, SuiteError> {
    if through.is_some() {
        if let Some(p) = plan.policies.iter().find(|p| p.kind != PolicyKind::Model) {
            return Err(SuiteError::BaselineElsewhere(p.label.clone()));
        }
    }
    let world = &base.simulator.world;
    let protractor = world.edge == EdgeKind::Protractor;
    let mut reports = Vec::new();
    for p in &plan.policies {
        let mut runners = Vec::new();
        for f in &p.files {
            let policy = OrtPolicy::open(f, library).map_err(|source| SuiteError::Load {
                path: f.clone(),
                source: Box::new(source),
            })?;
            let info = FileInfo {
                path: f.display().to_string(),
                model_hash: format!("{:016x}", policy.identity()),
            };
            let mut runner = PolicyRunner::new(
                policy,
                base.control.period_s,
                plan.settings.conditions.expiry_s,
            );
            runner.set_chunk_start(base.inference.chunk_start_s, base.control.period_s);
            runners.push((runner, info));
        }
        let mut rows = Vec::new();
        for &angle in &plan.angles {
            let mut per_file = Vec::new();
            let files = runners.len().max(1);
            for i in 0..files {
                let mut trials = Vec::new();
                for t in 0..plan.trials {
                    let seed = plan.first_seed + t;
                    if let Some(runner) = through.as_deref_mut() {
                        let path = &p.files[i];
                        let o = runner
                            .run(base, path, angle, seed, &plan.settings)
                            .map_err(|reason| SuiteError::Elsewhere {
                                path: path.clone(),
                                angle,
                                seed,
                                reason,
                            })?;
                        trials.push(o);
                        continue;
                    }
                    let pilot = match (p.kind, runners.get_mut(i)) {
                        (PolicyKind::Model, Some((r, _))) => Pilot::Policy(r),
                        (PolicyKind::Replay, Some((r, _))) => Pilot::Replay(r),
                        _ => Pilot::Hold,
                    };
                    let o =
                        run_trial(base, pilot, angle, seed, &plan.settings).map_err(|source| {
                            SuiteError::Step {
                                path: p.files.get(i).cloned().unwrap_or_default(),
                                source: Box::new(source),
                            }
                        })?;
                    trials.push(o);
                }
                let row = file_row(i, trials);
                progress(&p.label, i, (!protractor).then_some(angle), &row);
                per_file.push(row);
            }
            rows.push(summarise(p, (!protractor).then_some(angle), per_file));
        }
        reports.push(PolicyReport {
            label: p.label.clone(),
            kind: p.kind,
            model_kind: p.model_kind,
            files: runners.into_iter().map(|(_, i)| i).collect(),
            rows,
        });
    }
    Ok(Report {
        through_processes: through.is_some(),
        conditions: plan.settings.conditions,
        edge: if protractor { "protractor" } else { "ruler" },
        seconds: plan.settings.seconds,
        trials: plan.trials,
        first_seed: plan.first_seed,
        trial_set: trial_set(plan.first_seed),
        success_length_mm: world.success_length_m * 1e3,
        edge_contact_mm: world.edge_contact_m * 1e3,
        stray_beyond_mm: world.edge_tolerance_m * 1e3,
        baseline_fails_at_most: BASELINE_FAILS_AT_MOST,
        policies: reports,
    })
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        0.0
    } else {
        s / n as f64
    }
}

fn file_row(file: usize, trials: Vec<TrialOutcome>) -> FileRow {
    let successes = trials.iter().filter(|o| o.success).count();
    let clean = trials.iter().filter(|o| o.clean).count();
    FileRow {
        file,
        successes,
        success_rate: successes as f64 / trials.len().max(1) as f64,
        clean,
        clean_rate: clean as f64 / trials.len().max(1) as f64,
        mean_drawn_mm: mean(trials.iter().map(|o| o.drawn_m * 1e3)),
        trials,
    }
}

fn summarise(p: &Policy, angle: Option<f64>, per_file: Vec<FileRow>) -> Row {
    let rates: Vec<f64> = per_file.iter().map(|f| f.success_rate).collect();
    let clean: Vec<f64> = per_file.iter().map(|f| f.clean_rate).collect();
    let range = |v: &[f64]| {
        [
            v.iter().copied().fold(f64::INFINITY, f64::min),
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        ]
    };
    let m = mean(rates.iter().copied());
    let std = (mean(rates.iter().map(|r| (r - m).powi(2)))).sqrt();
    let all: Vec<&TrialOutcome> = per_file.iter().flat_map(|f| &f.trials).collect();
    let fold_max = |v: Vec<f64>| v.into_iter().reduce(f64::max);
    let distances: Vec<f64> = all.iter().filter_map(|o| o.after_line_distance_m).collect();
    let strays: Vec<f64> = all.iter().filter_map(|o| o.after_line_stray_m).collect();
    let arc = all.first().and_then(|o| o.arc_deg).map(|_| {
        let degs: Vec<f64> = all.iter().filter_map(|o| o.arc_deg).collect();
        ArcSummary {
            mean_deg: mean(degs.iter().copied()),
            min_deg: degs.iter().copied().fold(f64::INFINITY, f64::min),
            share_60_deg: degs.iter().filter(|d| **d >= 60.0).count() as f64 / degs.len() as f64,
        }
    });
    Row {
        angle_deg: angle,
        success_rate: m,
        success_range: range(&rates),
        success_std: std,
        clean_rate: mean(clean.iter().copied()),
        clean_range: range(&clean),
        mean_drawn_mm: mean(all.iter().map(|o| o.drawn_m * 1e3)),
        arc,
        after_line_excursions: distances.iter().filter(|d| **d > EXCURSION_M).count(),
        after_line_stray_trials: strays.iter().filter(|s| **s > 0.0).count(),
        after_line_max_distance_mm: fold_max(distances).map(|d| d * 1e3),
        after_line_max_stray_mm: fold_max(strays).map(|d| d * 1e3),
        safety_stopped_trials: all.iter().filter(|o| o.safety_stops > 0).count(),
        paper_success_rate: match (p.kind, p.model_kind, angle) {
            (PolicyKind::Model, Some(k), Some(a)) if !p.label.contains("position") => {
                paper_rate(k, a)
            }
            _ => None,
        },
        per_file,
    }
}

/// Success of `row` as text, the paper's criterion then clean success: `17/20 (85 %); clean
/// 12/20` for one file, `85 % (80-90 %, 3 seeds); clean 60 % (55-65 %)` for more.
pub fn success_cell(row: &Row) -> String {
    match row.per_file.as_slice() {
        [one] => format!(
            "{}/{} ({:.0} %); clean {}/{}",
            one.successes,
            one.trials.len(),
            one.success_rate * 100.0,
            one.clean,
            one.trials.len()
        ),
        files => format!(
            "{:.0} % ({:.0}-{:.0} %, {} seeds); clean {:.0} % ({:.0}-{:.0} %)",
            row.success_rate * 100.0,
            row.success_range[0] * 100.0,
            row.success_range[1] * 100.0,
            files.len(),
            row.clean_rate * 100.0,
            row.clean_range[0] * 100.0,
            row.clean_range[1] * 100.0,
        ),
    }
}

/// The angles (one entry per row) where hold and every open-loop replay fail (the columns that
/// show learning), and, with `ablation`, the position-only model too (where force information
/// is what the models need).
pub fn baselines_fail_at(r: &Report, ablation: bool) -> Vec<Option<f64>> {
    let Some(first) = r.policies.first() else {
        return Vec::new();
    };
    let baselines: Vec<&PolicyReport> = r
        .policies
        .iter()
        .filter(|p| p.kind != PolicyKind::Model || (ablation && p.label.contains("position")))
        .collect();
    if baselines.is_empty() {
        return Vec::new();
    }
    (0..first.rows.len())
        .filter(|i| {
            baselines
                .iter()
                .all(|p| p.rows[*i].success_rate <= r.baseline_fails_at_most)
        })
        .map(|i| first.rows[i].angle_deg)
        .collect()
}

fn angle_text(a: Option<f64>) -> String {
    a.map_or("protractor".into(), |a| format!("{a} deg"))
}

/// The tables in Markdown: success beside the paper's, then lengths and what happened after
/// the line.
pub fn markdown(r: &Report) -> String {
    let c = &r.conditions;
    let mut s = format!(
        "Conditions `{}`; {} trials of {} s per angle and file {}, seeds from {} (the {} set); \
         success: >= {:.0} mm drawn along the {} on the paper with the pencil touching it \
         (within {:.1} mm), the paper's criterion; clean: that, no safety stop, no pencil mark \
         farther than {:.0} mm from the edge, and the tip within {:.0} mm of the edge after the \
         line. Ruler placed by hand: +-{:.0} mm along its normal, +-{:.0} mm along \
         its edge, +-{:.0} deg; friction x{}-{}; slave inertia and gravity +-{:.0} %; paper \
         height +-{:.0} mm; encoder noise {:.1}-{:.1} mrad; latency {:.0} +- {:.0} ms; point 1 \
         +-{:.0} mm, {:.0}-{:.0} mm above the paper.\n\n",
        c.name,
        r.trials,
        r.seconds,
        if r.through_processes {
            "through the real processes in real time"
        } else {
            "in virtual time"
        },
        r.first_seed,
        match r.trial_set {
            "dev" => "development",
            "test" => "held-out test",
            other => other,
        },
        r.success_length_mm,
        r.edge,
        r.edge_contact_mm,
        r.stray_beyond_mm,
        EXCURSION_M * 1e3,
        c.edge_offset_m * 1e3,
        c.ruler_shift_m * 1e3,
        c.ruler_angle_deg,
        c.friction_scale[0],
        c.friction_scale[1],
        c.inertia_spread * 100.0,
        c.paper_height_m * 1e3,
        c.encoder_noise_rad[0] * 1e3,
        c.encoder_noise_rad[1] * 1e3,
        c.latency_s * 1e3,
        c.latency_jitter_s * 1e3,
        c.start_jitter_m * 1e3,
        c.start_height_m[0] * 1e3,
        c.start_height_m[1] * 1e3,
    );
    let Some(first) = r.policies.first() else {
        return s;
    };
    let angles: Vec<Option<f64>> = first.rows.iter().map(|row| row.angle_deg).collect();
    s += "| policy |";
    for a in &angles {
        s += &format!(" {} |", angle_text(*a));
    }
    s += " paper |\n|---|";
    s += &"---|".repeat(angles.len() + 1);
    s += "\n";
    for p in &r.policies {
        s += &format!("| {} |", p.label);
        for row in &p.rows {
            s += &format!(" {} |", success_cell(row));
        }
        let paper: Vec<String> = p
            .rows
            .iter()
            .filter_map(|row| {
                row.paper_success_rate
                    .map(|v| format!("{:.0} %", v * 100.0))
            })
            .collect();
        s += &format!(
            " {} |\n",
            if paper.is_empty() {
                "-".into()
            } else {
                paper.join(" / ")
            }
        );
    }
    let list = |angles: Vec<Option<f64>>, none: &str| {
        if angles.is_empty() {
            none.to_owned()
        } else {
            angles
                .iter()
                .map(|a| angle_text(*a))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    if r.policies.iter().any(|p| p.kind != PolicyKind::Model) {
        s += &format!(
            "\nHold and every open-loop replay at or below {:.0} % (the columns that show learning): {}.\n",
            r.baseline_fails_at_most * 100.0,
            list(baselines_fail_at(r, false), "none (no column here is evidence of learning)")
        );
    } else {
        s += "\nNo baselines were run with these trials (`--baselines`): this table cannot tell \
              learning from what a fixed motion or a hold would do.\n";
    }
    if r.policies.iter().any(|p| p.label.contains("position")) {
        s += &format!(
            "The position-only model at or below {:.0} % as well (where force information is needed): {}.\n",
            r.baseline_fails_at_most * 100.0,
            list(baselines_fail_at(r, true), "none")
        );
    }
    s += "\n| policy | angle | mean drawn | after the line: farthest tip | trials > 10 mm | stray marks (most) | trials with stray marks | safety stops |";
    let protractor = first.rows.iter().any(|row| row.arc.is_some());
    if protractor {
        s += " arc followed (mean / fewest) | trials >= 60 deg |";
    }
    s += "\n|---|---|---|---|---|---|---|---|";
    if protractor {
        s += "---|---|";
    }
    s += "\n";
    for p in &r.policies {
        for row in &p.rows {
            let n: usize = row.per_file.iter().map(|f| f.trials.len()).sum();
            s += &format!(
                "| {} | {} | {:.1} mm | {} | {}/{n} | {} | {}/{n} | {}/{n} |",
                p.label,
                angle_text(row.angle_deg),
                row.mean_drawn_mm,
                row.after_line_max_distance_mm
                    .map_or("-".into(), |d| format!("{d:.1} mm")),
                row.after_line_excursions,
                row.after_line_max_stray_mm
                    .map_or("-".into(), |d| format!("{d:.1} mm")),
                row.after_line_stray_trials,
                row.safety_stopped_trials,
            );
            if let Some(a) = row.arc {
                s += &format!(
                    " {:.0} / {:.0} deg | {:.0} % |",
                    a.mean_deg,
                    a.min_deg,
                    a.share_60_deg * 100.0
                );
            }
            s += "\n";
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn families_drop_the_seed_suffix() {
        assert_eq!(family(Path::new("models/model2-seed3.onnx")), "model2");
        assert_eq!(
            family(Path::new("model2-position-only-seed2.onnx")),
            "model2-position-only"
        );
        assert_eq!(family(Path::new("model1.onnx")), "model1");
        assert_eq!(family(Path::new("a-seedling.onnx")), "a-seedling");
    }
}
