//! Tasks of the underwater distillation paper (seed 000): the UwDepth teacher and the GuideDepth
//! student with its distillation variants.

use fathom_autograd::Var;
use fathom_data::Batch;
use fathom_models::kd_student::{
    clamp_eval, kd_training_loss, teacher_features, KdInputs, KdStudent, KdVariant, TeacherTap,
};
use fathom_models::uwdepth::prior::{
    prior_from_points, select_prior_points, PriorPoint, MAX_PRIOR_POINTS,
};
use fathom_models::uwdepth::UwDepth;
use fathom_nn::loss::bins::{bins_chamfer_loss, ChamferOptions};
use fathom_nn::loss::depth::{rmse, silog, SilogOptions};
use fathom_nn::metrics::EvalOptions;
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{InterpMode, InterpTarget};
use fathom_tensor::{Error, Result, Rng, Tensor};

use super::data::DataInfo;
use super::zoo::load_weights;
use crate::train::{LossOutput, Task};

/// UwDepth's 2-channel prior (`N×2×H/2×W/2`) from a batch's sparse depth: at most 200 points per
/// image, chosen with a generator seeded by the sample index (so a sample always gets the same
/// points), as UwDepth's loader draws a random subset. A batch without sparse depth gets the
/// all-zero "no priors" input, and a `N×2×H/2×W/2` map in the sparse slot is taken as a ready-made
/// prior.
pub fn batch_prior(batch: &Batch) -> Result<Tensor<f32>> {
    let s = batch.rgb.shape();
    let (n, h, w) = (s[0], s[2], s[3]);
    let (ph, pw) = (h.div_ceil(2), w.div_ceil(2));
    let Some(sparse) = &batch.sparse else {
        return Ok(Tensor::zeros(&[n, 2, ph, pw]));
    };
    // A ready-made prior (`fathom predict --input` with a `prior` tensor) passes through.
    if sparse.shape() == [n, 2, ph, pw] {
        return Ok(sparse.clone());
    }
    let mut priors = Vec::with_capacity(n);
    for i in 0..n {
        let map = sparse.narrow(0, i, 1)?;
        let data = map.data();
        let points: Vec<PriorPoint> = data
            .iter()
            .enumerate()
            .filter(|(_, &d)| d > 0.0)
            .map(|(k, &d)| PriorPoint {
                row: (k / w) as f32 * ph as f32 / h as f32,
                col: (k % w) as f32 * pw as f32 / w as f32,
                depth: d,
            })
            .collect();
        let mut rng = Rng::seed(batch.indices[i] as u64 ^ 0x9E37_79B9);
        let chosen = select_prior_points(&points, MAX_PRIOR_POINTS, &mut rng);
        priors.push(prior_from_points(&chosen, ph, pw)?);
    }
    Tensor::stack(&priors.iter().collect::<Vec<_>>(), 0)
}

/// A map resized with nearest neighbours (targets and masks must not be blurred).
fn nearest(t: &Tensor<f32>, h: usize, w: usize) -> Result<Tensor<f32>> {
    t.interpolate(InterpTarget::Size(h, w), InterpMode::Nearest)
}

/// The UwDepth teacher with its training loss `0.6·SILog + 0.1·chamfer + 0.3·RMSE` on the
/// half-resolution output.
pub struct UwDepthTask {
    net: UwDepth,
    eval: EvalOptions,
}

impl UwDepthTask {
    /// A randomly initialised UwDepth for data described by `info`.
    pub fn new(rng: &mut Rng, info: &DataInfo) -> Result<Self> {
        Ok(UwDepthTask {
            net: UwDepth::new(rng),
            eval: info.eval.clone(),
        })
    }
}

impl Task for UwDepthTask {
    fn name(&self) -> String {
        "uwdepth".into()
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let prior = batch_prior(batch)?;
        let out = self
            .net
            .forward(&Var::constant(batch.rgb.clone()), &Var::constant(prior))?;
        let (h, w) = (out.depth.shape()[2], out.depth.shape()[3]);
        let gt = nearest(&batch.depth, h, w)?;
        let mask = nearest(&batch.mask, h, w)?;
        let s = silog(&out.depth, &gt, Some(&mask), &SilogOptions::uwdepth())?;
        let r = rmse(&out.depth, &gt, Some(&mask))?;
        let nb = out.bin_edges.shape()[1];
        let edges_lo = out.bin_edges.narrow(1, 0, nb - 1)?;
        let edges_hi = out.bin_edges.narrow(1, 1, nb - 1)?;
        let centers = edges_lo.add(&edges_hi)?.mul_scalar(0.5);
        let c = bins_chamfer_loss(&centers, &gt, Some(&mask), &ChamferOptions::uwdepth())?;
        let parts = vec![
            ("silog".to_string(), s.value().data()[0] as f64),
            ("chamfer".to_string(), c.value().data()[0] as f64),
            ("rmse".to_string(), r.value().data()[0] as f64),
        ];
        let loss = s
            .mul_scalar(0.6)
            .add(&c.mul_scalar(0.1))?
            .add(&r.mul_scalar(0.3))?;
        Ok(LossOutput { loss, parts })
    }
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let prior = batch_prior(batch)?;
        let out = self
            .net
            .forward(&Var::constant(batch.rgb.clone()), &Var::constant(prior))?;
        let s = batch.rgb.shape();
        out.depth.value().interpolate(
            InterpTarget::Size(s[2], s[3]),
            InterpMode::Bilinear {
                align_corners: true,
            },
        )
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}

/// Parses a KD variant name: `baseline`, `kd`, `kd-gtm`, `kd-gtm-glfm` (GTM and GLFM on the
/// inputs of the published tables, [`KdInputs::Taps`]), or `kd-gtm-paper`, `kd-gtm-glfm-paper`
/// (the paper's inputs, [`KdInputs::Paper`]); empty = `kd-gtm-glfm`.
pub fn parse_variant(s: &str) -> Result<(KdVariant, KdInputs)> {
    let (v, inputs) = match s.strip_suffix("-paper") {
        Some(v @ ("kd-gtm" | "kd-gtm-glfm")) => (v, KdInputs::Paper),
        _ => (s, KdInputs::Taps),
    };
    let variant = match v {
        "baseline" => KdVariant::Baseline,
        "kd" => KdVariant::Kd,
        "kd-gtm" => KdVariant::KdGtm,
        "" | "kd-gtm-glfm" => KdVariant::KdGtmGlfm,
        other => {
            return Err(Error::invalid(
                "model",
                format!(
                    "unknown model.variant {other:?}; use baseline, kd, kd-gtm, kd-gtm-glfm, \
                     kd-gtm-paper or kd-gtm-glfm-paper"
                ),
            ))
        }
    };
    Ok((variant, inputs))
}

/// The GuideDepth student with the loss of eq. 7, `0.3·RMSE + 0.7·SILog + α·L_KD`, distilling a
/// frozen UwDepth teacher's range-attention maps for the `kd*` variants.
pub struct StudentTask {
    net: KdStudent,
    teacher: Option<UwDepth>,
    alpha: f64,
    eval: EvalOptions,
}

impl StudentTask {
    /// A student of `variant`; distilling variants need `teacher` weights.
    pub fn new(
        variant: &str,
        alpha: f64,
        teacher: &str,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let (kind, _) = parse_variant(variant)?;
        let teacher = if kind.distils() {
            if teacher.is_empty() {
                return Err(Error::invalid(
                    "model",
                    format!(
                        "variant {kind:?} distils a teacher: set model.teacher to UwDepth weights (train one with model.name = \"uwdepth\")"
                    ),
                ));
            }
            let t = UwDepth::new(rng);
            load_weights(&t, teacher, "uwdepth (teacher)")?;
            Some(t)
        } else {
            None
        };
        Self::with_teacher(variant, alpha, teacher, rng, info)
    }

    /// A student of `variant` distilling `teacher` as it is (a distilling variant without one
    /// trains without the KD term). `fathom bench` passes a randomly initialised UwDepth: the
    /// time of a step does not depend on the teacher's weights.
    pub fn with_teacher(
        variant: &str,
        alpha: f64,
        teacher: Option<UwDepth>,
        rng: &mut Rng,
        info: &DataInfo,
    ) -> Result<Self> {
        let (variant, inputs) = parse_variant(variant)?;
        let teacher = teacher.filter(|_| variant.distils());
        if let Some(t) = &teacher {
            t.set_training(false);
        }
        Ok(StudentTask {
            net: KdStudent::with_inputs(variant, inputs, rng),
            teacher,
            alpha,
            eval: info.eval.clone(),
        })
    }
}

impl Task for StudentTask {
    fn name(&self) -> String {
        format!(
            "kd-student ({:?}, {:?} inputs)",
            self.net.variant, self.net.inputs
        )
    }
    fn module(&self) -> &dyn Module<f32> {
        &self.net
    }
    fn loss(&mut self, batch: &Batch) -> Result<LossOutput> {
        let out = self.net.forward_all(&Var::constant(batch.rgb.clone()))?;
        let teacher = match (&self.teacher, &out.kd_features) {
            (Some(t), Some(_)) => Some(teacher_features(
                t,
                &batch.rgb,
                &batch_prior(batch)?,
                TeacherTap::RangeMaps,
            )?),
            _ => None,
        };
        let kd = match (&teacher, &out.kd_features) {
            (Some(ft), Some(fs)) => Some((ft, fs)),
            _ => None,
        };
        let l = kd_training_loss(&out.depth, &batch.depth, Some(&batch.mask), kd, self.alpha)?;
        let mut parts = vec![
            ("rmse".to_string(), l.rmse.value().data()[0] as f64),
            ("silog".to_string(), l.silog.value().data()[0] as f64),
        ];
        if let Some(k) = &l.kd {
            parts.push(("kd".to_string(), k.value().data()[0] as f64));
        }
        Ok(LossOutput {
            loss: l.total,
            parts,
        })
    }
    fn predict(&self, batch: &Batch) -> Result<Tensor<f32>> {
        let y = self.net.forward(&Var::constant(batch.rgb.clone()))?;
        Ok(clamp_eval(y.value(), self.eval.max_depth as f32))
    }
    fn eval_options(&self) -> EvalOptions {
        self.eval.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variant_names_choose_the_module_inputs() {
        use KdInputs::{Paper, Taps};
        let cases = [
            ("", (KdVariant::KdGtmGlfm, Taps)),
            ("baseline", (KdVariant::Baseline, Taps)),
            ("kd", (KdVariant::Kd, Taps)),
            ("kd-gtm", (KdVariant::KdGtm, Taps)),
            ("kd-gtm-glfm", (KdVariant::KdGtmGlfm, Taps)),
            ("kd-gtm-paper", (KdVariant::KdGtm, Paper)),
            ("kd-gtm-glfm-paper", (KdVariant::KdGtmGlfm, Paper)),
        ];
        for (name, want) in cases {
            assert_eq!(parse_variant(name).unwrap(), want, "{name:?}");
        }
        // Without GTM there are no module inputs to choose.
        for bad in ["kd-paper", "baseline-paper", "-paper", "kd-gtm-glfm-taps"] {
            let e = parse_variant(bad).unwrap_err().to_string();
            assert!(e.contains("unknown model.variant"), "{bad:?}: {e}");
        }
    }
}
