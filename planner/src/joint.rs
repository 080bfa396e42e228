//! Both stages together: the behaviour stage's argmin, then the trajectory stage on it.

use std::time::{Duration, Instant};

use ipc_types::{Behaviour, CUT_NO_REFINEMENT, CUT_REFINEMENT, Plan, PlanStatus, RefinementStatus, Snapshot};

use crate::behaviour::{BehaviourPlan, ObstacleScope, PlanError, Planner, Prepared, Stop};
use crate::costs::sum_over_time;
use crate::trajectory::{RefineConfig, TrajectoryPlan, refine, refine_in};
use crate::weights::Weights;
use crate::workspace::Workspace;

/// The answer of a full planning cycle.
#[derive(Debug, Clone)]
pub struct JointPlan {
    /// The behaviour stage's choice `τ*`.
    pub behaviour: BehaviourPlan,
    /// The trajectory stage's answer: the refined trajectory, or `τ*` and why.
    pub trajectory: TrajectoryPlan,
}

impl JointPlan {
    /// The status of the trajectory that is sent: a refinement is within the vehicle's limits
    /// (refinement rejects any that is not), so it is colliding if it overlaps an obstacle and
    /// feasible otherwise, whatever `τ*` was; an unrefined answer is `τ*`, with its status.
    pub fn status(&self) -> PlanStatus {
        let t = &self.trajectory;
        if !t.status.refined() {
            self.behaviour.status
        } else if t.refined.overlap > 0.0 {
            PlanStatus::Colliding
        } else {
            PlanStatus::Ok
        }
    }

    /// The wire form for snapshot `sequence`: the returned trajectory with its behaviour-stage
    /// sub-costs and total and its status, `τ*`'s total as the coarse cost, the refinement's
    /// status, and the version of the weights both stages used.
    pub fn to_wire(&self, sequence: u64) -> Box<Plan> {
        let mut p = Plan::new_boxed();
        self.write_wire(sequence, &mut p);
        p
    }

    /// [`Self::to_wire`] into existing storage (a loaned shared-memory response, say): no
    /// allocation, every field written.
    pub fn write_wire(&self, sequence: u64, p: &mut Plan) {
        self.behaviour.write_wire(sequence, p);
        let t = &self.trajectory;
        p.status = self.status() as u8;
        p.refinement = t.status as u8;
        p.sub_costs = sum_over_time(&t.tensor);
        p.total_cost = if t.status.refined() { t.refined.behaviour_cost } else { self.behaviour.total };
        p.coarse_cost = self.behaviour.total;
        p.trajectory.clear();
        for s in t.trajectory.iter().take(ipc_types::MAX_PLAN_STEPS) {
            // Capacity is checked by `take`.
            let _ = p.trajectory.push(*s);
        }
        if t.budget_cut {
            p.cut |= CUT_REFINEMENT;
        }
        if t.status == RefinementStatus::NoTime {
            p.cut |= CUT_NO_REFINEMENT;
        }
        p.timings.trajectory_us = t.total_us;
        p.timings.total_us = p.timings.prepare_us + p.timings.behaviour_us + p.timings.trajectory_us;
    }
}

/// What the stages took in earlier cycles, to decide what fits what is left of a deadline: a
/// trajectory stage that cannot finish its set-up and checks in time is not started, and when
/// preparing every behaviour would not leave the search time, only keeping the lane is prepared.
///
/// Every estimate keeps moving whichever way a cycle goes, so that one slow cycle (a stall of
/// the machine) cannot lock a stage out for good: a stage that is not run still lets its
/// estimate decay, or follows it from what was run.
#[derive(Debug, Clone)]
pub struct StageTimes {
    /// The longest set-up of recent cycles (decaying 5 % a cycle, run or not), µs.
    setup_us: f64,
    /// Preparing every behaviour, µs (0 until seen): a moving average of completed
    /// preparations; at least the time an unfinished one took; while only the lane is
    /// prepared, the lane's time scaled by `ratio`.
    prepare_us: f64,
    /// Preparing the lane alone, µs (moving average).
    lane_us: f64,
    /// Preparing every behaviour over preparing the lane alone (moving average; 3 until seen).
    ratio: f64,
}

/// Weight of the newest cycle in the moving averages.
const AVERAGE: f64 = 0.2;

impl Default for StageTimes {
    /// Before any cycle, a cautious 1 ms set-up; preparation unknown (everything is tried).
    fn default() -> Self {
        StageTimes { setup_us: 1000.0, prepare_us: 0.0, lane_us: 0.0, ratio: 3.0 }
    }
}

fn average(old: f64, new: f64) -> f64 {
    if old > 0.0 { old + AVERAGE * (new - old) } else { new }
}

impl StageTimes {
    /// Whether preparing every behaviour fits `share` (the behaviour stage's time) with half
    /// as much again left for the search.
    pub fn prepare_all_fits(&self, share: Duration) -> bool {
        share.as_secs_f64() * 1e6 >= 1.5 * self.prepare_us
    }

    /// Learns from a cycle's preparation: of every behaviour (`all`) or of the lane alone,
    /// `completed` or given up at the deadline after `took`.
    pub fn observe_prepare(&mut self, all: bool, took: Duration, completed: bool) {
        let us = took.as_secs_f64() * 1e6;
        match (all, completed) {
            (true, true) => {
                if self.lane_us > 0.0 {
                    self.ratio = average(self.ratio, (us / self.lane_us).max(1.0));
                }
                self.prepare_us = average(self.prepare_us, us);
            }
            // It takes longer than that: not worth trying while the lane alone says so.
            (true, false) => self.prepare_us = self.prepare_us.max(us),
            (false, _) => {
                self.lane_us = average(self.lane_us, us);
                self.prepare_us = self.lane_us * self.ratio;
            }
        }
    }

    /// The least time worth starting the trajectory stage with: its set-up, a fallback check and
    /// the final check each cost about one set-up; with an iteration's worth on top.
    pub fn refine_floor(&self) -> Duration {
        Duration::from_secs_f64(self.setup_us * 4.0 / 1e6)
    }

    /// Learns from a cycle (`None`: the stage was not run): the peak decays by 5 % a cycle, so a
    /// slower spell is remembered for a while and a faster machine is trusted soon.
    pub fn observe(&mut self, t: Option<&TrajectoryPlan>) {
        let seen = t.map_or(0.0, |t| t.setup_us);
        self.setup_us = seen.max(self.setup_us * 0.95);
    }
}

impl Planner {
    /// A full planning cycle that answers by `deadline`: the behaviour stage may use up to 75 %
    /// of the time (it is anytime: past its share it returns the best candidate so far, see
    /// [`Prepared::argmin_until`]; with none yet the search goes on until its first, up to
    /// `deadline`, [`Prepared::argmin_until_or`]; when earlier cycles say that preparing every
    /// behaviour would not leave the search time, only keeping the lane is prepared and
    /// searched); the trajectory stage runs on what is left if that is at least
    /// [`StageTimes::refine_floor`], with the rest as its budget, and otherwise `τ*` is the
    /// answer (`RefinementStatus::NoTime`). [`PlanError::Deadline`] if the preparation did not end
    /// by the share or the search had no candidate by `deadline`.
    pub fn plan_until(
        &self,
        snap: &Snapshot,
        weights: &Weights,
        cfg: &RefineConfig,
        deadline: Instant,
        times: &mut StageTimes,
    ) -> Result<JointPlan, PlanError> {
        self.plan_until_in(snap, weights, cfg, deadline, times, &mut Workspace::new())
    }

    /// As [`Self::plan_until`], in the buffers of the planning thread's workspace `ws` (the same
    /// plan, without allocating the cycle's buffers again).
    pub fn plan_until_in(
        &self,
        snap: &Snapshot,
        weights: &Weights,
        cfg: &RefineConfig,
        deadline: Instant,
        times: &mut StageTimes,
        ws: &mut Workspace,
    ) -> Result<JointPlan, PlanError> {
        self.plan_until_in_then(snap, weights, cfg, deadline, times, ws, |plan| plan)
    }

    /// As [`Self::plan_until_in`], handing the plan to `then` as soon as it is made, on this
    /// thread, and returning what `then` returns: a caller that sends the plan from `then` (the
    /// service) sends it before this waits for the pool's other threads. One that the kernel
    /// descheduled in the middle of an ordering estimate or a task of the behaviour search (the
    /// search goes on without it, see `Prepared::argmin_until_or_then`) then delays only the
    /// return from here, not the answer. (The preparation's parallel phases still wait for
    /// every thread.)
    #[allow(clippy::too_many_arguments)]
    pub fn plan_until_in_then<R>(
        &self,
        snap: &Snapshot,
        weights: &Weights,
        cfg: &RefineConfig,
        deadline: Instant,
        times: &mut StageTimes,
        ws: &mut Workspace,
        then: impl FnOnce(Result<JointPlan, PlanError>) -> R,
    ) -> R {
        let start = Instant::now();
        let share = deadline.saturating_duration_since(start).mul_f64(0.75);
        let behaviour_deadline = start + share;
        let all = times.prepare_all_fits(share);
        let only: &[Behaviour] = if all { Behaviour::ALL } else { &[Behaviour::KeepLane] };
        // The preparation stops at the share: its phases are too coarse to run up to the deadline
        // itself (one that did answered after the budget). The search reads the clock per
        // candidate, so with nothing yet it may go on to the deadline: better an unrefined plan
        // than none.
        let prepared = self.prepare_in(snap, ObstacleScope::Candidates, Some(behaviour_deadline), only, ws);
        times.observe_prepare(all, start.elapsed(), prepared.is_ok());
        let prepared = match prepared {
            Ok(p) => p,
            Err(e) => return then(Err(e)),
        };
        let stop = Stop { deadline: Some(behaviour_deadline), last: Some(deadline) };
        let refine_scratch = &mut ws.refine;
        let out = prepared.with_scratch(|scratch| {
            rayon::in_place_scope(|scope| {
                let mut behaviour = match prepared.argmin_in(scope, weights, stop, scratch) {
                    Ok(b) => b,
                    Err(e) => return then(Err(e)),
                };
                // Leaving behaviours out is cutting the search.
                behaviour.cut |= !all;
                let left = deadline.saturating_duration_since(Instant::now());
                let trajectory = if left >= times.refine_floor() {
                    let cfg = RefineConfig { budget: Some(left), ..cfg.clone() };
                    let t = refine_in(&prepared, &behaviour, weights, &cfg, refine_scratch);
                    times.observe(Some(&t));
                    t
                } else {
                    times.observe(None);
                    refine_scratch.unrefined(&behaviour, prepared.config().dt, RefinementStatus::NoTime)
                };
                then(Ok(JointPlan { behaviour, trajectory }))
            })
        });
        ws.recycle(prepared);
        out
    }
}

impl Prepared {
    /// The behaviour stage's argmin, then the trajectory stage on it.
    pub fn plan_joint(&self, weights: &Weights, cfg: &RefineConfig) -> Result<JointPlan, PlanError> {
        let behaviour = self.argmin(weights)?;
        let trajectory = refine(self, &behaviour, weights, cfg);
        Ok(JointPlan { behaviour, trajectory })
    }
}

impl Planner {
    /// A full planning cycle: prepare, behaviour stage, trajectory stage.
    pub fn plan_joint(&self, snap: &Snapshot, weights: &Weights, cfg: &RefineConfig) -> Result<JointPlan, PlanError> {
        self.prepare(snap)?.plan_joint(weights, cfg)
    }
}

impl Workspace {
    /// Keeps a plan's own vectors (its trajectories, controls and tensors) for the next cycle's
    /// plan, once the caller is done with it (the service, once it is on the wire): with it, a
    /// warm cycle allocates nothing.
    pub fn recycle_plan(&mut self, plan: JointPlan) {
        let JointPlan { behaviour, trajectory } = plan;
        self.behaviour.search.keep(behaviour.tensor, behaviour.trajectory);
        self.refine.keep(trajectory);
    }
}
