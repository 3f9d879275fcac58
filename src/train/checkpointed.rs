//! The optimizer state a resumable checkpoint holds: the trainer's optimizer and the training
//! state a task keeps itself (the optimizers it steps in
//! [`Task::custom_step`](super::Task::custom_step), a GAN's image pool), as one [`Optimizer`]
//! for `save_training` / `load_training`.

use fathom_autograd::Grads;
use fathom_nn::optim::{Optimizer, ParamGroup};
use fathom_tensor::{Result, Tensor};

/// Prefix of the task's own state in the checkpoint (`optim.task.<name>`).
const TASK: &str = "task.";

/// The trainer's optimizer (`main`) with the task's training state (`task`) under [`TASK`]:
/// updates and groups are `main`'s; `state` writes both, `load_state` restores `main` and leaves
/// the task's part in `task` for [`Task::load_training_state`](super::Task::load_training_state).
pub(crate) struct Checkpointed<'a> {
    /// The trainer's optimizer.
    pub main: &'a mut dyn Optimizer<f32>,
    /// The task's training state: what [`Task::training_state`](super::Task::training_state)
    /// returned before a save, what the checkpoint held after a load.
    pub task: Vec<(String, Tensor<f32>)>,
}

impl Optimizer<f32> for Checkpointed<'_> {
    fn step(&mut self, grads: &Grads<f32>) -> Result<()> {
        self.main.step(grads)
    }
    fn groups(&self) -> &[ParamGroup<f32>] {
        self.main.groups()
    }
    fn groups_mut(&mut self) -> &mut [ParamGroup<f32>] {
        self.main.groups_mut()
    }
    fn state(&self) -> Vec<(String, Tensor<f32>)> {
        let mut s = self.main.state();
        s.extend(
            self.task
                .iter()
                .map(|(k, t)| (format!("{TASK}{k}"), t.clone())),
        );
        s
    }
    fn load_state(&mut self, state: &[(String, Tensor<f32>)]) -> Result<()> {
        let (task, main): (Vec<_>, Vec<_>) = state
            .iter()
            .cloned()
            .partition(|(k, _)| k.starts_with(TASK));
        self.task = task
            .into_iter()
            .map(|(k, t)| (k[TASK.len()..].to_string(), t))
            .collect();
        self.main.load_state(&main)
    }
}
