//! A scripted pipeline stopped at its decision points, one env step per
//! decision: the policy state under `PackPlace-v0` (the placement decision
//! of V2) and `PackPrimitive-v1` (every decision of V1), on any cell (the
//! simulator's in training, the hardware cell in deployment).
//!
//! The pipeline is the oracle ([`ScriptedPipeline`], Sec. VI-C): it senses,
//! ranks, checks and plans from sensor data, and at each decision point in
//! [`DecisionPoints`] it stops with its own decision pending
//! ([`ScriptedPipeline::pending`]). The env step ends there; the next
//! action decides it ([`Choice`]), and the pipeline runs on to its next
//! decision. With [`Choice::Own`] at every decision a run is the pipeline's
//! own run bit for bit, so the scripted action of such an id *is* the
//! pipeline.
//!
//! The budget is `tightpack eval`'s: pipeline steps (one pick attempt each,
//! with what follows it), not env steps.

use crate::cell::Cell;
use crate::pipeline::{
    Choice, DecisionPoints, PackingPolicy, PackingTask, Pending, PolicyStats, ScriptedPipeline,
    StepDecisions, StepOutcome,
};
use crate::primitives::Residual;

/// What one env step of a [`DecisionAgent`] did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DecisionStep {
    /// The slot an object was placed into in this step.
    pub placed: Option<usize>,
    /// The pipeline is done or gave up (the episode ends).
    pub done: bool,
    /// The pipeline has used its step budget (the episode is truncated).
    pub out_of_budget: bool,
    /// Pipeline steps begun in this env step.
    pub attempts: usize,
    /// Topples in this step.
    pub topples: usize,
    /// Fine corrections executed in this step.
    pub corrections: usize,
    /// Planar push length the placements of this step commanded (m).
    pub push_m: f64,
    /// The last pipeline outcome.
    pub last: Option<StepOutcome>,
}

impl DecisionStep {
    /// The episode ends here (done, or out of budget).
    pub fn ends(&self) -> bool {
        self.done || self.out_of_budget
    }
}

/// How an id encodes a pending decision as its action (the scripted
/// action): the decision, the task, the action to write (zeroed).
pub type Encoder = fn(&Pending, &PackingTask, &mut [f32]);

/// A pipeline stopped at `points`, with a budget of pipeline steps, and the
/// pending decision's encoding in the id's action space (the scripted
/// action).
pub struct DecisionAgent {
    pipe: ScriptedPipeline,
    points: DecisionPoints,
    budget: usize,
    pipeline_steps: usize,
    encode: Encoder,
    scripted: Option<Vec<f32>>,
    action_len: usize,
}

impl DecisionAgent {
    /// `pipe` (reset for the episode) stopped at `points`, with a budget of
    /// `steps_per_object` × the task's count pipeline steps; `encode`
    /// writes a pending decision as an action of `action_len` components.
    pub fn new(
        pipe: ScriptedPipeline,
        points: DecisionPoints,
        task: &PackingTask,
        steps_per_object: usize,
        action_len: usize,
        encode: Encoder,
    ) -> Self {
        Self {
            pipe,
            points,
            budget: steps_per_object.max(1) * task.count.max(1),
            pipeline_steps: 0,
            encode,
            scripted: None,
            action_len,
        }
    }

    /// The pending decision's encoding (none when nothing is pending).
    pub fn scripted(&self) -> Option<&[f32]> {
        self.scripted.as_deref()
    }

    /// Write the scripted action (the pending decision's encoding; zeros
    /// when nothing is pending). Always true.
    pub fn scripted_action(&self, out: &mut [f32]) -> bool {
        match &self.scripted {
            Some(a) => out[..a.len()].copy_from_slice(a),
            None => out.fill(0.0),
        }
        true
    }

    fn encode_pending(&mut self, task: &PackingTask) {
        self.scripted = self.pipe.pending().map(|p| {
            let mut a = vec![0.0f32; self.action_len];
            (self.encode)(p, task, &mut a);
            a
        });
    }

    /// The pipeline.
    pub fn pipeline(&self) -> &ScriptedPipeline {
        &self.pipe
    }

    /// The decision the episode waits at, if any.
    pub fn pending(&self) -> Option<&Pending> {
        self.pipe.pending()
    }

    /// Pipeline steps begun so far.
    pub fn pipeline_steps(&self) -> usize {
        self.pipeline_steps
    }

    /// Run the pipeline from the start of the episode to its first decision
    /// (or the end of the run).
    pub fn start(&mut self, cell: &mut dyn Cell, task: &PackingTask) -> DecisionStep {
        let before = (self.pipe.stats(), self.pipe.filled_slots().to_vec());
        let mut out = DecisionStep::default();
        self.advance(cell, task, &mut out);
        self.count(&before, &mut out);
        self.encode_pending(task);
        out
    }

    /// One step: the pending decision decided by `choice`, then the
    /// pipeline on to its next decision, the end of the run or of the
    /// budget (without a pending decision, only the latter).
    pub fn step(
        &mut self,
        cell: &mut dyn Cell,
        task: &PackingTask,
        choice: Choice,
    ) -> DecisionStep {
        let before = (self.pipe.stats(), self.pipe.filled_slots().to_vec());
        let mut out = DecisionStep::default();
        if self.pending().is_some() {
            let o = self
                .pipe
                .resume(cell, task, choice, &Residual::default(), self.points);
            out.last = Some(o.clone());
            match o {
                StepOutcome::Done | StepOutcome::Failed(_) => out.done = true,
                StepOutcome::Placing { .. }
                | StepOutcome::Deciding(_)
                | StepOutcome::Transferred { .. }
                | StepOutcome::Progress(_) => {}
            }
        }
        if self.pending().is_none() && !out.done {
            self.advance(cell, task, &mut out);
        }
        self.count(&before, &mut out);
        self.encode_pending(task);
        out
    }

    /// The step's counters: what the pipeline's grew by since `before`
    /// (its statistics and filled slots then); the slot the step placed an
    /// object into (the first newly filled: a step places at most one).
    fn count(&self, before: &(PolicyStats, Vec<bool>), out: &mut DecisionStep) {
        let (stats, filled) = before;
        let after = self.pipe.stats();
        out.topples = after.topples - stats.topples;
        out.corrections = after.corrections - stats.corrections;
        out.push_m = after.push_distance_m - stats.push_distance_m;
        out.placed = self
            .pipe
            .filled_slots()
            .iter()
            .enumerate()
            .find(|(i, f)| **f && !filled.get(*i).copied().unwrap_or(false))
            .map(|(i, _)| i);
    }

    /// Pipeline steps until one stops at a decision, the run ends, or the
    /// budget is used.
    fn advance(&mut self, cell: &mut dyn Cell, task: &PackingTask, out: &mut DecisionStep) {
        while self.pipeline_steps < self.budget {
            self.pipeline_steps += 1;
            out.attempts += 1;
            let o = self
                .pipe
                .step_to_decision(cell, task, &StepDecisions::default(), self.points);
            out.last = Some(o.clone());
            match o {
                StepOutcome::Placing { .. } | StepOutcome::Deciding(_) => return,
                StepOutcome::Done | StepOutcome::Failed(_) => {
                    out.done = true;
                    return;
                }
                StepOutcome::Transferred { .. } | StepOutcome::Progress(_) => {}
            }
        }
        out.out_of_budget = true;
    }
}
