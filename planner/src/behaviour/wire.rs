//! The behaviour stage's plan in its wire form.

use ipc_types::Plan;

use super::BehaviourPlan;

impl BehaviourPlan {
    /// The wire form of this plan, for snapshot `sequence`, with the version of the weights it
    /// was made with.
    pub fn to_wire(&self, sequence: u64) -> Box<Plan> {
        let mut p = Plan::new_boxed();
        self.write_wire(sequence, &mut p);
        p
    }

    /// [`Self::to_wire`] into existing storage: no allocation, every field written.
    pub fn write_wire(&self, sequence: u64, p: &mut Plan) {
        *p = Plan::default();
        p.sequence = sequence;
        p.cut = if self.cut { ipc_types::CUT_SEARCH } else { 0 };
        p.weights_version = self.weights_version;
        p.behaviour = self.id.behaviour.code();
        p.status = self.status as u8;
        p.candidates_evaluated = self.candidates as u32;
        p.candidates_feasible = self.lon_feasible as u32;
        p.candidates_costed = self.fully_costed as u32;
        p.total_cost = self.total;
        p.coarse_cost = self.total;
        p.sub_costs = self.sub_costs;
        for s in self.trajectory.iter().take(ipc_types::MAX_PLAN_STEPS) {
            // Capacity is checked by `take`.
            let _ = p.trajectory.push(*s);
        }
        p.timings = self.timings;
    }
}
