//! The runs of the underwater distillation paper (seed 000) as the example binaries
//! `train_uwdepth`, `train_kd_student` and `kd_ablation` make them: one [`KdBudget`] (resolution,
//! data size, epochs, recipe) turned into the teacher's and each student's [`ExperimentConfig`],
//! on top of `configs/kd_underwater_{uwdepth,student}.toml`, with the run names the ablation
//! tables look up (`kd_teacher`, `kd_<variant>_a<10·α>`).

use std::path::{Path, PathBuf};

use fathom_tensor::{Error, Result};

use super::ExperimentConfig;

/// The teacher's config file, embedded.
pub const TEACHER_CONFIG: &str = include_str!("../../configs/kd_underwater_uwdepth.toml");
/// The student's config file, embedded.
pub const STUDENT_CONFIG: &str = include_str!("../../configs/kd_underwater_student.toml");

/// Size and recipe of the distillation runs.
#[derive(Clone, Debug)]
pub struct KdBudget {
    /// Input height (UwDepth needs ≥ 49 mViT patches: (H/32)·(W/32) ≥ 49).
    pub height: usize,
    /// Input width.
    pub width: usize,
    /// Training samples (validation: a fifth of it, at least 8).
    pub samples: usize,
    /// Teacher epochs.
    pub teacher_epochs: usize,
    /// Student epochs.
    pub student_epochs: usize,
    /// Keep the configs' own recipes (the papers': AdamW 3e-4 one-cycle for UwDepth, Adam 1e-4
    /// with step decay for the student) instead of the short-budget one.
    pub paper_recipe: bool,
    /// Smoke-test mode: 16 samples, one epoch, run names suffixed `-quick`.
    pub quick: bool,
    /// Extra `section.key=value` overrides, applied last.
    pub sets: Vec<String>,
}

impl Default for KdBudget {
    /// The documented default: synthetic underwater scenes at 224×256, 320 training samples,
    /// teacher 10 and students 4 epochs — the whole ablation in about 1.5 h on 2 cores.
    fn default() -> Self {
        KdBudget {
            height: 224,
            width: 256,
            samples: 320,
            teacher_epochs: 10,
            student_epochs: 4,
            paper_recipe: false,
            quick: false,
            sets: vec![],
        }
    }
}

/// Usage text of the flags [`KdBudget::parse_flag`] understands.
pub const BUDGET_FLAGS: &str = "--height H --width W --samples N --teacher-epochs N \
     --student-epochs N --paper-recipe --quick --set section.key=value";

impl KdBudget {
    /// Consumes one command-line flag (and its value from `rest`) if it is a budget flag;
    /// returns whether it was. `tool` names the binary in errors.
    pub fn parse_flag<'a>(
        &mut self,
        tool: &'static str,
        flag: &str,
        rest: &mut impl Iterator<Item = &'a String>,
    ) -> Result<bool> {
        let mut num = || -> Result<usize> {
            rest.next()
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| Error::invalid(tool, format!("{flag} needs a number")))
        };
        match flag {
            "--height" => self.height = num()?,
            "--width" => self.width = num()?,
            "--samples" => self.samples = num()?,
            "--teacher-epochs" => self.teacher_epochs = num()?,
            "--student-epochs" => self.student_epochs = num()?,
            "--paper-recipe" => self.paper_recipe = true,
            "--quick" => self.quick = true,
            "--set" => {
                let kv = rest
                    .next()
                    .ok_or_else(|| Error::invalid(tool, "--set needs section.key=value"))?;
                self.sets.push(kv.clone());
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    fn suffix(&self) -> &'static str {
        if self.quick {
            "-quick"
        } else {
            ""
        }
    }

    fn config(
        &self,
        base: &str,
        source: &str,
        name: &str,
        recipe: &[&str],
        epochs: usize,
        extra: &[String],
    ) -> Result<ExperimentConfig> {
        let (samples, epochs) = if self.quick {
            (16, 1)
        } else {
            (self.samples, epochs)
        };
        let mut sets = vec![
            format!("name=\"{name}{}\"", self.suffix()),
            format!("data.height={}", self.height),
            format!("data.width={}", self.width),
            format!("data.train_samples={samples}"),
            format!("data.val_samples={}", (samples / 5).max(8)),
            format!("train.epochs={epochs}"),
        ];
        if !self.paper_recipe {
            sets.extend(recipe.iter().map(|s| s.to_string()));
        }
        sets.extend(extra.iter().cloned());
        sets.extend(self.sets.iter().cloned());
        ExperimentConfig::from_toml(base, source, &sets)
    }

    /// The UwDepth teacher's run (`kd_teacher`). It keeps the paper's AdamW one-cycle peaking at
    /// 3e-4 in the short budget too: at 1e-3 the training loss rose again after the warm-up and
    /// validation RMSE stalled at the constant predictor's.
    pub fn teacher(&self) -> Result<ExperimentConfig> {
        self.config(
            TEACHER_CONFIG,
            "configs/kd_underwater_uwdepth.toml",
            "kd_teacher",
            &[],
            self.teacher_epochs,
            &[],
        )
    }

    /// Where [`KdBudget::teacher`]'s best weights end up.
    pub fn teacher_weights(&self) -> Result<PathBuf> {
        Ok(self
            .teacher()?
            .run_dir()
            .join("checkpoints/best.safetensors"))
    }

    /// A student run (`kd_<variant>_a<10·α>`) distilling `teacher` (ignored by `baseline`).
    /// Short-budget recipe: Adam one-cycle peaking at 1e-3 instead of 1e-4 with step decay.
    pub fn student(&self, variant: &str, alpha: f64, teacher: &Path) -> Result<ExperimentConfig> {
        let name = format!("kd_{variant}_a{}", (alpha * 10.0).round() as u32);
        self.config(
            STUDENT_CONFIG,
            "configs/kd_underwater_student.toml",
            &name,
            &["train.schedule=\"one_cycle\"", "train.lr=1e-3"],
            self.student_epochs,
            &[
                format!("model.variant=\"{variant}\""),
                format!("model.alpha={alpha}"),
                format!("model.teacher=\"{}\"", teacher.display()),
            ],
        )
    }
}
