//! `planner-learner`: train the planner's weights on recorded driving, and evaluate them.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};
use ipc_types::{Behaviour, EgoState};
use learner::data::{self, Demonstration, Split};
use learner::metrics::{self, Summary};
use learner::train::{Objective, Stages};
use planner::{Planner, WeightLayout, Weights};
use rayon::prelude::*;

/// Writes a line to stdout; a closed pipe ends the command quietly.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

#[derive(Parser)]
#[command(name = "planner-learner", about = "Learn the planner's weights from human driving")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Variant {
    /// `w`: 30 weights.
    W,
    /// `w_b`: 30 per behaviour.
    Wb,
    /// `w_b^t`: 30 per behaviour and time bucket.
    Wbt,
}

impl Variant {
    fn name(self) -> &'static str {
        match self {
            Variant::W => "w",
            Variant::Wb => "w_b",
            Variant::Wbt => "w_b^t",
        }
    }

    fn layout(self) -> WeightLayout {
        match self {
            Variant::W => WeightLayout::Global,
            Variant::Wb => WeightLayout::PerBehaviour,
            Variant::Wbt => WeightLayout::PerBehaviourTime,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
enum ObjectiveArg {
    /// Max-margin on the behaviour planner (B+M).
    Bm,
    /// Max-margin pre-training, then max-margin and imitation through the trajectory planner
    /// (B+M+J+I).
    Bmi,
}

#[derive(Clone, Copy, ValueEnum)]
enum Baseline {
    /// Constant velocity along the current heading.
    Cv,
    /// The sampled candidate nearest to the human at 3 s: the best any weights can reach with
    /// the behaviour stage alone.
    Nearest,
    /// Oracle ACC: the lane the human ends in, IDM behind its leader (fitted on the train split).
    Acc,
    /// PT: the behaviour planner along the lane's path only, with max-margin weights learned
    /// that way (`--weights`, or the ones built in: `learner/weights/ngsim-pt-bm.json`).
    Pt,
    /// The human's own recorded (smoothed) trajectory: a control for the overlap measure,
    /// which it should pass wherever the recording is consistent.
    Human,
}

/// The PT baseline's weights as committed (`learner/train-all.sh`), built in so that `eval
/// --baseline pt` runs anywhere.
const PT_WEIGHTS: &str = include_str!("../weights/ngsim-pt-bm.json");

/// Training settings a user may want to change (the rest: `learner::train::Settings`).
#[derive(clap::Args)]
struct Knobs {
    /// Step size of the exponentiated-gradient update.
    #[arg(long, default_value_t = learner::train::Settings::default().rate)]
    rate: f64,
    /// Demonstrations per minibatch.
    #[arg(long, default_value_t = learner::train::Settings::default().batch)]
    batch: usize,
    /// What the hinge holds up as the demonstration.
    #[arg(long, value_enum, default_value = "nearest")]
    target: learner::maxmargin::Target,
    /// Violators the hinge averages over.
    #[arg(long, default_value_t = learner::maxmargin::Settings::default().top_k)]
    top_k: usize,
    /// Task-loss offset for a candidate of another behaviour than the human's, m.
    #[arg(long, default_value_t = learner::maxmargin::Settings::default().behaviour_offset)]
    behaviour_offset: f64,
    /// Task-loss offset for a candidate that overlaps a road user, m.
    #[arg(long, default_value_t = learner::maxmargin::Settings::default().overlap_offset)]
    overlap_offset: f64,
    /// Hold the target below the trajectory planner's refined answer too, not only below the
    /// sampled candidates (`false`: the lattice alone, as the PT baseline is trained).
    #[arg(long, default_value_t = learner::maxmargin::Settings::default().refined_violator, action = clap::ArgAction::Set)]
    refined_violator: bool,
    /// The refined violator's weight against the K sampled violators together.
    #[arg(long, default_value_t = learner::maxmargin::Settings::default().refined_weight)]
    refined_weight: f64,
    /// Weight of the imitation direction against the max-margin one.
    #[arg(long, default_value_t = learner::train::Settings::default().imitation_weight)]
    imitation_weight: f64,
    /// Where imitation's unrolled steps start: the trajectory planner's optimum from the
    /// human's controls (the paper's) or the human's controls themselves.
    #[arg(long, value_enum, default_value = "optimum")]
    imitation_start: learner::imitation::Start,
    /// A lower bound on one sub-cost's weights, in every behaviour and time bucket, held from
    /// the start and after every step (repeatable; NAME as `planner sub-costs` lists it), e.g.
    /// `--floor distance_vehicle=2`.
    #[arg(long = "floor", value_name = "NAME=MIN", value_parser = learner::train::Floor::parse)]
    floors: Vec<learner::train::Floor>,
}

#[derive(Subcommand)]
enum Command {
    /// Train on the train split of the episodes, validating each epoch on the validation split.
    Train {
        /// Directories of CommonRoad files (with a MANIFEST.csv saying each file's overlap group).
        #[arg(long, num_args = 1.., default_value = "data/ngsim")]
        episodes: Vec<PathBuf>,
        #[arg(long, value_enum, default_value = "w")]
        variant: Variant,
        #[arg(long, value_enum, default_value = "bm")]
        objective: ObjectiveArg,
        #[arg(long, default_value_t = 6)]
        epochs: usize,
        /// Epochs of max-margin alone before joint training (bmi).
        #[arg(long, default_value_t = 3)]
        pretrain: usize,
        /// Where the validation split comes from (default: the `--episodes` directories). A
        /// service log is all training data, so training on one needs this.
        #[arg(long, num_args = 1..)]
        validate: Vec<PathBuf>,
        /// Use at most this many training demonstrations (0: all).
        #[arg(long, default_value_t = 0)]
        limit: usize,
        /// Where the learned weights go (a weight file `planner --weights` reads). Written after
        /// every epoch (atomically), with the epoch it was written after.
        #[arg(long)]
        out: PathBuf,
        /// Continue from `--out` if it is a checkpoint of this run (same variant and objective).
        #[arg(long)]
        resume: bool,
        /// After each epoch, push the weights into this running service (each a version newer
        /// than the service's when training started); prints the version it accepted.
        #[arg(long)]
        push: Option<String>,
        /// The PT baseline: the planner restricted to its lane's path (no lane changes), the
        /// human's trajectory costed along it.
        #[arg(long)]
        path_only: bool,
        /// The planner each epoch is validated with, and so the one the served epoch is chosen
        /// for (default: by the objective, `behaviour` for bm and `joint` for bmi; `joint` with
        /// bm chooses max-margin weights for the planner B+M+J evaluates).
        #[arg(long, value_enum)]
        select: Option<Stages>,
        /// Start from these weights instead of the hand-set ones (expanded to the variant's
        /// layout: a `w` file can start `w_b` or `w_b^t`). The start is validated too and served
        /// if no epoch beats it. With `--resume` and a checkpoint, the checkpoint is the start.
        #[arg(long)]
        init: Option<PathBuf>,
        #[command(flatten)]
        knobs: Knobs,
    },
    /// The paper's tables (Table I/III: L2, comfort, progress, behaviour; Table II/IV: overlap)
    /// on a split (or several, pooled): the baselines, the hand-set weights, and for each
    /// variant B+M (the behaviour planner with max-margin weights), B+M+J (both stages, the same
    /// weights) and B+M+J+I (both stages, jointly learned weights), from the files
    /// `ngsim-{variant}-bm.json` and `ngsim-{variant}-bmi.json` of `--weights-dir` (a missing
    /// file is a missing row).
    Report {
        #[arg(long, num_args = 1.., default_value = "data/ngsim")]
        episodes: Vec<PathBuf>,
        #[arg(long, default_value = "learner/weights")]
        weights_dir: PathBuf,
        /// The split to report on; several are pooled, episode by episode (their drives stay
        /// apart: no vehicle is in two splits).
        #[arg(long, value_enum, num_args = 1.., default_value = "test")]
        split: Vec<Split>,
        /// Also write the tables as Markdown here.
        #[arg(long)]
        markdown: Option<PathBuf>,
    },
    /// The learner process: tail a running service's episode log, train on the drives it logs
    /// (from the service's current weights), and push a new version whenever it is no worse on
    /// the validation split of `--validate`.
    Follow {
        /// The service's `--log-dir`.
        #[arg(long)]
        logs: PathBuf,
        #[arg(long)]
        service: String,
        /// Directories whose validation split gates every push (all of a directory without a
        /// MANIFEST.csv).
        #[arg(long, num_args = 1.., default_value = "data/ngsim")]
        validate: Vec<PathBuf>,
        /// Where the learner keeps what it has used, to resume after a restart.
        #[arg(long, default_value = "planner-learner-follow.json")]
        checkpoint: PathBuf,
        /// Demonstrations to wait for before each round of training.
        #[arg(long, default_value_t = 32)]
        min_batch: usize,
        #[arg(long, default_value_t = 500)]
        poll_ms: u64,
        /// Stop after this many rounds (0: until SIGINT/SIGTERM).
        #[arg(long, default_value_t = 0)]
        rounds: usize,
        #[command(flatten)]
        knobs: Knobs,
    },
    /// Evaluate weights (the behaviour planner's plans) or a baseline on a split (or several,
    /// pooled).
    Eval {
        #[arg(long, num_args = 1.., default_value = "data/ngsim")]
        episodes: Vec<PathBuf>,
        /// Weights to plan with (for `--baseline pt`, PT weights).
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(long, value_enum)]
        baseline: Option<Baseline>,
        #[arg(long, value_enum, num_args = 1.., default_value = "test")]
        split: Vec<Split>,
        /// Evaluate both stages (the trajectory planner's answer) rather than the behaviour
        /// planner's `τ*`.
        #[arg(long, conflicts_with = "behaviour_only")]
        joint: bool,
        /// Evaluate the behaviour planner's `τ*` (the default).
        #[arg(long)]
        behaviour_only: bool,
        /// Plan along the lane's path only (PT: weights trained with `train --path-only`).
        #[arg(long)]
        path_only: bool,
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write every episode's plan here as JSON (its scenario, ego vehicle, time step,
        /// footprint, the plan's and the human's poses 0.1 s apart, and this evaluation's overlap
        /// flags), for a check by other tools: `learner/tools/crcc_check.py` replays them through
        /// CommonRoad's own collision checker.
        #[arg(long)]
        plans: Option<PathBuf>,
    },
    /// The planner settings learning and evaluation use, as a `planner-service --config` file
    /// (a `[planner]` table): a service that plans with learned weights should plan with these.
    /// `learner/planner.toml` is this output.
    Config {
        /// Write it here (default: standard output).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

fn load(dirs: &[PathBuf], min_future_s: f64) -> Result<Vec<Demonstration>, String> {
    let mut out = Vec::new();
    for d in dirs {
        out.extend(learner::sources::load_dir(d, Split::Test, min_future_s)?);
    }
    Ok(out)
}

/// The splits `--split` names, each once, in the order train, validation, test.
fn each_once(mut splits: Vec<Split>) -> Vec<Split> {
    splits.sort();
    splits.dedup();
    splits
}

/// What the tables' titles call `splits`: "test split", "validation and test splits".
fn splits_label(splits: &[Split]) -> String {
    match splits {
        [one] => format!("{} split", one.name()),
        [rest @ .., last] => {
            let rest: Vec<&str> = rest.iter().map(|s| s.name()).collect();
            format!("{} and {} splits", rest.join(", "), last.name())
        }
        [] => "no split".into(),
    }
}

fn print(s: &Summary) {
    say!(
        "{:<24} {:>5} episodes  L2 {:.2} / {:.2} / {:.2} m (median at 3 s {:.2})  jerk {:.3}  lat acc {:.3}  speed over {:.2} km/h  progress {:.1} m  behaviour differs {:.1} %  overlap {:.1} / {:.1} / {:.1} %",
        s.method,
        s.episodes,
        s.l2_1s,
        s.l2_2s,
        s.l2_3s,
        s.l2_3s_median,
        s.jerk,
        s.lateral_acceleration,
        s.speed_violation_kmh,
        s.progress,
        s.behaviour_differs,
        s.overlap_1s,
        s.overlap_2s,
        s.overlap_3s
    );
}

/// The training command's observer: progress bar, per-epoch line, checkpoint, curve, push.
struct Progress<'a> {
    bar: indicatif::ProgressBar,
    history: Vec<learner::train::Epoch>,
    settings: &'a learner::train::Settings,
    sources: &'a [String],
    train_examples: usize,
    out: &'a std::path::Path,
    curve: PathBuf,
    title: String,
    push: Option<&'a (client::WeightsClient, u64)>,
    failed: Option<String>,
    /// The epoch the file serves: the best mean L2 at 3 s on the validation split so far
    /// (ties: the earlier), its figure and weights.
    best: Option<(usize, f64, Weights)>,
}

impl learner::train::Observer for &mut Progress<'_> {
    fn batch(&mut self, epoch: usize, done: usize, total: usize, hinge: f64) {
        if done <= self.settings.batch {
            self.bar.reset();
            self.bar.set_length(total as u64);
            self.bar.set_prefix(epoch.to_string());
        }
        self.bar.set_position(done as u64);
        self.bar.set_message(format!("{hinge:.3}"));
    }

    fn epoch(&mut self, e: &learner::train::Epoch, w: &Weights, r: &learner::train::Resume) {
        self.bar.suspend(|| {
            say!(
                "epoch {:>3}: hinge {:.3}, imitation {:.4} m² ({} used, {} skipped) in {:.1} s ({:.1} examples/s); validation L2 {:.2} / {:.2} / {:.2} m, overlap at 3 s {:.1} %",
                e.epoch,
                e.loss,
                e.imitation_loss,
                e.used,
                e.skipped,
                e.seconds,
                e.examples_per_s,
                e.validation.l2_1s,
                e.validation.l2_2s,
                e.validation.l2_3s,
                e.validation.overlap_3s
            )
        });
        self.history.push(e.clone());
        let l2 = e.validation.l2_3s;
        if e.validation.episodes == 0 {
            self.best = None;
        } else if self.best.as_ref().is_none_or(|b| l2 < b.1) {
            self.best = Some((e.epoch, l2, w.clone()));
        }
        let selected = self.best.as_ref().map(|(epoch, _, w)| (*epoch, w));
        let text =
            learner::file::to_json(w, selected, self.settings, &self.history, r, self.sources, self.train_examples);
        if let Err(err) = learner::file::write_atomic(self.out, &text) {
            self.failed = Some(format!("{}: {err}", self.out.display()));
        }
        if let Err(err) = learner::curve::write(&self.curve, &self.title, &self.history) {
            self.bar.suspend(|| eprintln!("training curve: {err}"));
        }
        if let Some((c, base)) = self.push {
            let mut pushed = w.clone();
            pushed.version = base + e.epoch as u64;
            match c.push(&pushed) {
                Ok(v) => self.bar.suspend(|| say!("  pushed: the service accepted v{v}")),
                Err(err) => self.bar.suspend(|| say!("  pushed: refused ({err})")),
            }
        }
    }
}

/// A demonstration for training the PT baseline: no lane changes, the human costed along the
/// lane.
fn to_path_only(d: &mut Demonstration) {
    plan_path_only(d);
    d.episode.human_behaviour = Some(ipc_types::Behaviour::KeepLane);
}

/// A demonstration for evaluating the PT baseline: no lane changes (the human's behaviour kept,
/// for the metrics).
fn plan_path_only(d: &mut Demonstration) {
    d.episode.snapshot = learner::baselines::path_only(&d.episode.snapshot);
}

/// A method's metrics per episode (`None`: it could not be evaluated there), in the episodes'
/// order, and its summary.
struct Evaluated {
    each: Vec<Option<metrics::Metrics>>,
    /// The plan each metric was taken of (None where none was made, or not kept: the nearest
    /// candidate's).
    plans: Vec<Option<Vec<EgoState>>>,
    summary: Summary,
}

impl Evaluated {
    fn of(name: &str, each: Vec<Option<metrics::Metrics>>) -> Self {
        let plans = vec![None; each.len()];
        Self::with_plans(name, each, plans)
    }

    fn with_plans(name: &str, each: Vec<Option<metrics::Metrics>>, plans: Vec<Option<Vec<EgoState>>>) -> Self {
        let ms: Vec<metrics::Metrics> = each.iter().flatten().cloned().collect();
        Evaluated { summary: metrics::summarise(name, &ms), each, plans }
    }

    /// A baseline's plan (and behaviour) for each demonstration that has a recorded human to be
    /// judged against, in parallel.
    fn planned_by<F>(name: &str, demos: &[Demonstration], plan: F) -> Self
    where
        F: Fn(&Demonstration) -> Option<(Vec<EgoState>, Behaviour)> + Sync,
    {
        let plans = demos.par_iter().map(|d| d.episode.human.as_ref().and_then(|_| plan(d))).collect();
        Self::from_plans(name, demos, plans)
    }

    /// Metrics and plans from one plan (and its behaviour) per demonstration.
    fn from_plans(name: &str, demos: &[Demonstration], plans: Vec<Option<(Vec<EgoState>, Behaviour)>>) -> Self {
        let each = demos
            .iter()
            .zip(&plans)
            .map(|(d, p)| {
                let (t, b) = p.as_ref()?;
                let ep = &d.episode;
                Some(metrics::of(t, *b, ep, ep.human.as_deref()?, ep.human_behaviour))
            })
            .collect();
        Self::with_plans(name, each, plans.into_iter().map(|p| p.map(|(t, _)| t)).collect())
    }
}

/// Oracle ACC with IDM fitted on `train`, evaluated on `demos`.
fn acc(train: &[Demonstration], demos: &[Demonstration]) -> Result<Evaluated, String> {
    // A directory without a manifest (or one of held-out files only) has no train split to fit
    // on; fitting on nothing would pick the grid's first point at a mean of 0/0.
    let vendored;
    let (train, from) = if train.is_empty() {
        let dir = scenarios::ngsim_dir();
        let dir = dir.canonicalize().unwrap_or(dir);
        let all = load(std::slice::from_ref(&dir), data::MIN_FUTURE_S)
            .map_err(|e| format!("Oracle ACC: no train-split episodes given, and the vendored ones: {e}"))?;
        vendored = all.into_iter().filter(|d| d.split == Split::Train).collect::<Vec<_>>();
        (&vendored[..], format!(" of {} (none among the given episodes)", dir.display()))
    } else {
        (train, String::new())
    };
    if train.is_empty() {
        return Err("Oracle ACC: no train-split episodes to fit its IDM on".into());
    }
    let (idm, fit) = learner::baselines::fit_idm(train);
    say!("Oracle ACC: IDM fitted on {} train episodes{from} (mean L2 at 3 s {fit:.2} m): {idm:?}", train.len());
    Ok(Evaluated::planned_by(ACC, demos, |d| {
        Some((learner::baselines::acc(d, &idm)?, d.episode.human_behaviour.unwrap_or(Behaviour::KeepLane)))
    }))
}

/// Constant velocity along the recorded heading at the recorded speed.
fn cv(demos: &[Demonstration]) -> Evaluated {
    Evaluated::planned_by(CV, demos, |d| {
        Some((metrics::constant_velocity(&d.episode.snapshot.ego, 30), Behaviour::KeepLane))
    })
}

/// The human's own recorded trajectory, as the importer smoothed it.
fn human(demos: &[Demonstration]) -> Evaluated {
    Evaluated::planned_by("human (recorded)", demos, |d| {
        Some((d.episode.human.clone()?, d.episode.human_behaviour.unwrap_or(Behaviour::KeepLane)))
    })
}

/// The sampled candidate nearest to the human at 3 s (what the candidate set can represent).
fn nearest(planner: &Planner, demos: &[Demonstration]) -> Evaluated {
    let reach = learner::reach::all(planner, demos);
    let r: Vec<&learner::reach::Reach> = reach.iter().flatten().collect();
    let human_clear = r.iter().filter(|r| !r.human_overlaps).count();
    let clear_too = r.iter().filter(|r| !r.human_overlaps && r.clear_candidate).count();
    let rect_only = r.iter().filter(|r| r.clear_within_3s == Some(true)).count();
    say!(
        "{} episodes; the human clear of the recorded traffic in {human_clear}, and a clear candidate in {clear_too} of those \
         (by the planner's sub-costs over the horizon); of the other {}, {rect_only} have a candidate clear within 3 s by the \
         rectangles the human is judged by",
        r.len(),
        human_clear - clear_too
    );
    let each = reach.into_iter().map(|r| r.and_then(|r| r.nearest)).collect();
    Evaluated::of("nearest candidate (reach)", each)
}

/// The behaviour planner (`stages`) with `w` on `demos`.
fn planned(planner: &Planner, demos: &[Demonstration], w: &Weights, stages: Stages, name: &str) -> Evaluated {
    let plans = learner::train::plan_each(planner, demos, w, stages);
    let failed = plans.iter().filter(|m| m.is_none()).count();
    if failed > 0 {
        eprintln!("{name}: {failed} episodes could not be planned");
    }
    Evaluated::from_plans(name, demos, plans)
}

/// The baselines' rows, by the names the tables and the paired comparisons give them.
const CV: &str = "constant velocity";
const ACC: &str = "Oracle ACC";
const PT: &str = "PT (lane path only)";
/// The layouts' names in the weight files' names (`ngsim-{variant}-bm.json`) and the rows'.
const VARIANTS: [&str; 3] = ["w", "wb", "wbt"];

/// A learned row's name: the ablation (`B+M`, `B+M+J`, …) and the layout, as the tables give it
/// and the paired comparisons find it.
fn learned_row(ablation: &str, variant: &str) -> String {
    format!("{ablation} {variant}")
}

/// The orderings the tables are read for, each as a paired comparison on the episodes both
/// rows planned (`report`): per layout B+M+J against B+M, B+M+J+I against B+M+J and against
/// B+M, and B+M+J+I against each baseline. A pair whose row is missing is left out.
fn comparisons(demos: &[Demonstration], rows: &[Evaluated]) -> Vec<learner::compare::Paired> {
    let row = |name: &str| rows.iter().find(|r| r.summary.method == name);
    let mut wanted: Vec<(String, String)> = Vec::new();
    for v in VARIANTS {
        let (bm, bmj, bmi) = (learned_row("B+M", v), learned_row("B+M+J", v), learned_row("B+M+J+I", v));
        wanted.push((bm.clone(), bmj.clone()));
        wanted.push((bmj, bmi.clone()));
        wanted.push((bm, bmi.clone()));
        for base in [CV, ACC, PT] {
            wanted.push((base.to_string(), bmi.clone()));
        }
    }
    // What every pair shares per episode: its drive and whether the human changes lanes.
    let shared: Vec<(&str, bool)> = demos
        .iter()
        .map(|d| {
            let lane_change = d.episode.human_behaviour.is_some_and(|h| h != Behaviour::KeepLane);
            (learner::compare::drive_of(&d.episode.name), lane_change)
        })
        .collect();
    wanted
        .iter()
        .filter_map(|(a, b)| {
            let (ra, rb) = (row(a)?, row(b)?);
            let l2 = |r: &Evaluated, i: usize| r.each.get(i).and_then(|m| m.as_ref()).map(|m| m.l2[2]);
            let each: Vec<learner::compare::Episode> = shared
                .iter()
                .enumerate()
                .map(|(i, &(drive, lane_change))| learner::compare::Episode {
                    drive,
                    a: l2(ra, i),
                    b: l2(rb, i),
                    lane_change,
                })
                .collect();
            learner::compare::paired(a, b, &each)
        })
        .collect()
}

/// `eval --plans`: each planned episode's plan and the human's, with what another checker needs
/// to find the same moment in the scenario file (`snapshot.sequence` is the file's time step for
/// CommonRoad episodes). Poses are `[x, y, θ]` 0.1 s apart from now, to 3 s.
fn plans_json(method: &str, demos: &[Demonstration], ev: &Evaluated) -> serde_json::Value {
    let poses = |t: &[EgoState]| -> Vec<[f64; 3]> {
        t.iter().take(metrics::steps(metrics::AT_S[2]) + 1).map(|s| [s.x, s.y, s.theta]).collect()
    };
    let episodes: Vec<serde_json::Value> = demos
        .iter()
        .zip(&ev.plans)
        .zip(&ev.each)
        .filter_map(|((d, p), m)| {
            let (p, m) = (p.as_ref()?, m.as_ref()?);
            let ep = &d.episode;
            Some(serde_json::json!({
                "episode": ep.name,
                "time_step": ep.snapshot.sequence,
                "length": ep.snapshot.ego_length,
                "width": ep.snapshot.ego_width,
                "plan": poses(p),
                "human": ep.human.as_deref().map(poses),
                "overlap": m.overlap,
            }))
        })
        .collect();
    serde_json::json!({ "method": method, "seconds": metrics::AT_S, "episodes": episodes })
}

fn read_weights(p: &std::path::Path) -> Result<Weights, String> {
    let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
    Weights::from_json(&text).map_err(|e| format!("{}: {e}", p.display()))
}

fn settings(knobs: &Knobs, objective: Objective, epochs: usize, pretrain: usize) -> learner::train::Settings {
    let hinge = learner::maxmargin::Settings {
        target: knobs.target,
        top_k: knobs.top_k,
        behaviour_offset: knobs.behaviour_offset,
        overlap_offset: knobs.overlap_offset,
        refined_violator: knobs.refined_violator,
        refined_weight: knobs.refined_weight,
    };
    learner::train::Settings {
        objective,
        epochs,
        pretrain_epochs: pretrain,
        rate: knobs.rate,
        batch: knobs.batch,
        imitation_weight: knobs.imitation_weight,
        hinge,
        unrolled: learner::imitation::Settings {
            start: knobs.imitation_start,
            ..learner::imitation::Settings::default()
        },
        floors: knobs.floors.clone(),
        ..Default::default()
    }
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.command {
        Command::Train {
            episodes,
            validate,
            variant,
            objective,
            epochs,
            pretrain,
            limit,
            out,
            resume,
            push,
            path_only,
            select,
            init,
            knobs,
        } => {
            let mut train = Vec::new();
            for d in &episodes {
                train.extend(learner::sources::load_dir_only(d, Split::Test, data::HORIZON_S, Some(Split::Train))?);
            }
            // Validation needs only the future its metric looks at (L2 at 3 s), not the learning
            // horizon: every validation episode `eval` and `follow`'s gate judge, so an epoch is
            // chosen on the same episodes its figures are reported on.
            let mut validation = Vec::new();
            for d in if validate.is_empty() { &episodes } else { &validate } {
                validation.extend(learner::sources::load_dir_only(
                    d,
                    Split::Test,
                    data::MIN_FUTURE_S,
                    Some(Split::Validation),
                )?);
            }
            if path_only {
                train.iter_mut().for_each(to_path_only);
                validation.iter_mut().for_each(to_path_only);
            }
            if limit > 0 {
                train.truncate(limit);
            }
            say!("{} training and {} validation demonstrations", train.len(), validation.len());
            let planner = Planner::new(learner::planner_config()).map_err(|e| e.to_string())?;
            let objective = match objective {
                ObjectiveArg::Bm => Objective::MaxMargin,
                ObjectiveArg::Bmi => Objective::Joint,
            };
            let mut s = settings(&knobs, objective, epochs, pretrain);
            s.select = select;
            s.init = init.as_ref().map(|p| p.display().to_string());
            let stages = s.validated_with();
            let start = match &init {
                Some(p) => read_weights(p)?,
                None => Weights::hand_set(),
            };
            let mut w0 = start.expand_to(variant.layout()).map_err(|e| match &init {
                Some(p) => format!("--init {}: {e}", p.display()),
                None => e.to_string(),
            })?;
            // A learned start is a new file of its own layout: one version above the file it
            // came from, so that a service that took that file takes this one too.
            if init.is_some() {
                w0.version += 1;
            }
            // The start held to the floors too: it is validated, and may be served.
            w0 = learner::train::with_floors(&w0, &s.floors);
            let mut from = None;
            let mut history = Vec::new();
            let mut best = None;
            if resume && let Ok(text) = std::fs::read_to_string(&out) {
                let c = learner::file::checkpoint(&text).map_err(|e| format!("{}: {e}", out.display()))?;
                if c.weights.layout() != variant.layout() || c.objective != objective || c.validated_with != stages {
                    return Err(format!("{}: a checkpoint of another run", out.display()));
                }
                say!("resuming after epoch {} from {}", c.resume.epoch, out.display());
                // A file from before selection serves its last epoch.
                let (epoch, served) = c.selected.unwrap_or((c.resume.epoch, c.weights.clone()));
                best = match c.history.iter().find(|e| e.epoch == epoch) {
                    Some(e) => Some((epoch, e.validation.l2_3s, served)),
                    // The start (epoch 0, an `--init` file) has no row in the history: its
                    // figure is found again, as the first run found it (evaluation is
                    // deterministic), so that it still competes with the epochs to come.
                    None => {
                        let (start, _) = learner::train::evaluate(&planner, &validation, &served, stages, "start");
                        (start.episodes > 0).then_some((epoch, start.l2_3s, served))
                    }
                };
                w0 = c.weights;
                from = Some(c.resume);
                history = c.history;
            }
            let (before, _) = learner::train::evaluate(&planner, &validation, &w0, stages, "start");
            print(&before);
            // A resumed run compares its epochs with the checkpoint's: only on the same
            // validation episodes. The checkpoint's weights are its last epoch's, so (evaluation
            // being deterministic) they must give that epoch's figure again.
            if from.is_some()
                && let Some(last) = history.last()
                && (last.validation.episodes != before.episodes || last.validation.l2_3s != before.l2_3s)
            {
                return Err(format!(
                    "{}: its epochs were validated on {} episodes (L2 at 3 s {:.4} m after epoch {}), this run's \
                     validation gives {} ({:.4} m) with the same weights: another validation set; train afresh \
                     (without --resume)",
                    out.display(),
                    last.validation.episodes,
                    last.validation.l2_3s,
                    last.epoch,
                    before.episodes,
                    before.l2_3s
                ));
            }
            // A start that is itself learned competes with the epochs for being served.
            if init.is_some() && from.is_none() && before.episodes > 0 {
                best = Some((0, before.l2_3s, w0.clone()));
            }
            let sources: Vec<String> = episodes.iter().map(|p| p.display().to_string()).collect();
            let pusher = match &push {
                Some(name) => {
                    let c = client::WeightsClient::connect(name).map_err(|e| format!("--push {name}: {e}"))?;
                    let v = c.current().map_err(|e| format!("--push {name}: {e}"))?.version;
                    Some((c, v))
                }
                None => None,
            };
            let mut obs = Progress {
                bar: indicatif::ProgressBar::new(train.len() as u64),
                history,
                settings: &s,
                sources: &sources,
                train_examples: train.len(),
                out: &out,
                curve: out.with_extension("curve"),
                title: format!(
                    "{} {}",
                    variant.name(),
                    match (objective, stages) {
                        (Objective::Joint, _) => "B+M+J+I",
                        (Objective::MaxMargin, Stages::Behaviour) => "B+M",
                        (Objective::MaxMargin, Stages::Joint) => "B+M, chosen for B+M+J",
                    }
                ),
                push: pusher.as_ref(),
                failed: None,
                best,
            };
            obs.bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "epoch {prefix} [{bar:30}] {pos}/{len} {per_sec} (eta {eta}) hinge {msg}",
                )
                .map_err(|e| e.to_string())?
                .progress_chars("=> "),
            );
            let t0 = std::time::Instant::now();
            let w = learner::train::train(&planner, &train, &validation, &w0, from.as_ref(), &s, &mut obs);
            obs.bar.finish_and_clear();
            if let Some(e) = obs.failed {
                return Err(e);
            }
            match &obs.best {
                Some((epoch, l2, served)) => say!(
                    "weights v{} of epoch {epoch} (the best on validation: {l2:.2} m at 3 s) written to {} ({:.0} s)",
                    served.version,
                    out.display(),
                    t0.elapsed().as_secs_f64()
                ),
                None => {
                    say!("weights v{} written to {} ({:.0} s)", w.version, out.display(), t0.elapsed().as_secs_f64())
                }
            }
            Ok(())
        }
        Command::Follow { logs, service, validate, checkpoint, min_batch, poll_ms, rounds, knobs } => {
            let filter = tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
            let ansi = std::io::IsTerminal::is_terminal(&std::io::stderr());
            tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).init();
            let mut validation = Vec::new();
            for d in &validate {
                validation.extend(learner::sources::load_dir_only(
                    d,
                    Split::Validation,
                    data::MIN_FUTURE_S,
                    Some(Split::Validation),
                )?);
            }
            if validation.is_empty() {
                return Err("no validation demonstrations: the gate would have nothing to decide by".into());
            }
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(sig, stop.clone()).map_err(|e| format!("signal handler: {e}"))?;
            }
            let o = learner::follow::Options {
                logs,
                service,
                checkpoint,
                min_batch,
                poll: std::time::Duration::from_millis(poll_ms),
                rounds,
                train: settings(&knobs, Objective::MaxMargin, 1, 0),
            };
            tracing::info!(
                "following {} for `{}`; {} validation demonstrations",
                o.logs.display(),
                o.service,
                validation.len()
            );
            let gates = learner::follow::run(&o, &validation, &stop)?;
            let accepted = gates.iter().filter(|g| g.accepted).count();
            tracing::info!(
                "stopped after {} rounds: {accepted} pushed, {} refused",
                gates.len(),
                gates.len() - accepted
            );
            Ok(())
        }
        Command::Config { out } => {
            let text = learner::planner_toml()?;
            match out {
                Some(p) => std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?,
                None => print!("{text}"),
            }
            Ok(())
        }
        Command::Report { episodes, weights_dir, split, markdown } => {
            let splits = each_once(split);
            let all = load(&episodes, data::MIN_FUTURE_S)?;
            let train: Vec<Demonstration> = all.iter().filter(|d| d.split == Split::Train).cloned().collect();
            let demos: Vec<Demonstration> = all.into_iter().filter(|d| splits.contains(&d.split)).collect();
            let planner = Planner::new(learner::planner_config()).map_err(|e| e.to_string())?;
            // Every row with its per-episode metrics, for the paired comparisons.
            let mut rows = vec![cv(&demos), acc(&train, &demos)?];
            let pt_path = weights_dir.join("ngsim-pt-bm.json");
            if pt_path.exists() {
                let w = read_weights(&pt_path)?;
                let mut pt = demos.clone();
                pt.iter_mut().for_each(plan_path_only);
                rows.push(planned(&planner, &pt, &w, Stages::Behaviour, PT));
            }
            rows.push(nearest(&planner, &demos));
            let hand = Weights::hand_set();
            rows.push(planned(&planner, &demos, &hand, Stages::Behaviour, "hand-set B"));
            rows.push(planned(&planner, &demos, &hand, Stages::Joint, "hand-set B+J"));
            for v in VARIANTS {
                for (file, stages, name) in [
                    ("bm", Stages::Behaviour, "B+M"),
                    // The paper's hinge (the human as the target), for comparison: `w` only.
                    ("bm-human", Stages::Behaviour, "B+M (human as target)"),
                    ("bm", Stages::Joint, "B+M+J"),
                    // Max-margin over the sampled candidates alone (no refined violator), for
                    // comparison: `w` only.
                    ("bm-lattice", Stages::Behaviour, "B+M (lattice violators only)"),
                    ("bm-lattice", Stages::Joint, "B+M+J (lattice violators only)"),
                    ("bmi", Stages::Joint, "B+M+J+I"),
                ] {
                    let path = weights_dir.join(format!("ngsim-{v}-{file}.json"));
                    if !path.exists() {
                        continue;
                    }
                    let w = read_weights(&path)?;
                    rows.push(planned(&planner, &demos, &w, stages, &learned_row(name, v)));
                }
            }
            let pairs = comparisons(&demos, &rows);
            let rows: Vec<Summary> = rows.into_iter().map(|r| r.summary).collect();
            for r in &rows {
                print(r);
            }
            let md = learner::report::markdown(&rows, &pairs, &splits_label(&splits));
            say!("\n{md}");
            if let Some(p) = markdown {
                std::fs::write(&p, md).map_err(|e| format!("{}: {e}", p.display()))?;
            }
            Ok(())
        }
        Command::Eval { episodes, weights, baseline, split, joint, behaviour_only: _, path_only, json, plans } => {
            let splits = each_once(split);
            if weights.is_some()
                && matches!(baseline, Some(Baseline::Cv | Baseline::Acc | Baseline::Nearest | Baseline::Human))
            {
                return Err("--weights goes with no --baseline, or with --baseline pt".into());
            }
            if plans.is_some() && matches!(baseline, Some(Baseline::Nearest)) {
                return Err("--plans: the nearest candidate's plans are not kept (its metrics are)".into());
            }
            let all = load(&episodes, data::MIN_FUTURE_S)?;
            let train: Vec<Demonstration> = all.iter().filter(|d| d.split == Split::Train).cloned().collect();
            let mut demos: Vec<Demonstration> = all.into_iter().filter(|d| splits.contains(&d.split)).collect();
            if path_only || matches!(baseline, Some(Baseline::Pt)) {
                demos.iter_mut().for_each(plan_path_only);
            }
            let planner = Planner::new(learner::planner_config()).map_err(|e| e.to_string())?;
            let stages = if joint { Stages::Joint } else { Stages::Behaviour };
            let evaluated = match baseline {
                Some(Baseline::Cv) => cv(&demos),
                Some(Baseline::Acc) => acc(&train, &demos)?,
                Some(Baseline::Nearest) => nearest(&planner, &demos),
                Some(Baseline::Human) => human(&demos),
                Some(Baseline::Pt) => {
                    let w = match &weights {
                        Some(p) => read_weights(p)?,
                        None => Weights::from_json(PT_WEIGHTS).map_err(|e| format!("built-in PT weights: {e}"))?,
                    };
                    planned(&planner, &demos, &w, stages, PT)
                }
                None => {
                    let w = match &weights {
                        Some(p) => read_weights(p)?,
                        None => Weights::hand_set(),
                    };
                    let name = weights.map_or("hand-set".to_string(), |p| p.display().to_string());
                    let name = if joint { format!("{name} (joint)") } else { name };
                    planned(&planner, &demos, &w, stages, &name)
                }
            };
            let summary = &evaluated.summary;
            print(summary);
            if let Some(p) = json {
                let per_episode: Vec<serde_json::Value> = demos
                    .iter()
                    .zip(&evaluated.each)
                    .map(|(d, m)| {
                        let human = d.episode.human_behaviour.map(Behaviour::name);
                        serde_json::json!({ "episode": d.episode.name, "human_behaviour": human, "metrics": m })
                    })
                    .collect();
                let mut doc = serde_json::to_value(summary).map_err(|e| e.to_string())?;
                if let serde_json::Value::Object(m) = &mut doc {
                    m.insert("per_episode".into(), serde_json::Value::from(per_episode));
                }
                let text = serde_json::to_string_pretty(&doc).map_err(|e| e.to_string())?;
                std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
            }
            if let Some(p) = plans {
                let doc = plans_json(&summary.method, &demos, &evaluated);
                let text = serde_json::to_string(&doc).map_err(|e| e.to_string())?;
                std::fs::write(&p, text).map_err(|e| format!("{}: {e}", p.display()))?;
                say!("plans of {} episodes written to {}", evaluated.plans.iter().flatten().count(), p.display());
            }
            Ok(())
        }
    }
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("planner-learner: {e}");
            ExitCode::FAILURE
        }
    }
}
