//! The lightweight underwater KD student (seed 000, "Towards Lightweight Underwater Depth
//! Estimation", Fig. 2 and eqs. 2–7; docs/models/kd_student.md): GuideDepth for the local map M_l (eq. 2), the
//! Global Transformation Module (GTM, Fig. 2(b)) distilled from UwDepth's features (eq. 3) and
//! producing the global map M_g, and the Global-Local Fusion Module (GLFM, Fig. 2(c)) producing
//! M_f and the final depth ŷ.
//!
//! No public code exists; the choices marked **[ours]** in docs/models/kd_student.md are followed:
//! - every map is metric depth in metres through `softplus`; clamped to [0.1 m, the protocol's
//!   maximum depth] only at evaluation ([`clamp_eval`]), the same cap the teacher's predictions
//!   get from the protocol;
//! - GTM reads GuideDepth's `up_2` output (16×H/2×W/2) and GLFM cat[RGB, M_l, M_g]
//!   ([`KdInputs::Taps`], the modules of the published tables), or, as the paper's Fig. 2 and
//!   eqs. 3–6 give them, the RGB image and cat[M_l, M_g] ([`KdInputs::Paper`]); the KD tap F_S
//!   is 48×H/4×W/4 either way;
//! - the teacher tap F_T is UwDepth's range-attention maps R (48×H_T/2×W_T/2), the teacher
//!   running at its native 480×640; both sides are max-pooled to the same 8×8-pixel cells
//!   ([`kd_pool_options`]: teacher k4/s4, student k2/s2 at equal input sizes).
//!
//! Variant choices of ours where the paper is silent (Table I of the paper):
//! - `Kd` (distilling directly) taps `up_1`'s output (32×H/4×W/4) through a 1×1 conv to 48
//!   channels (`kd_align`, 1,584 parameters, invisible at the paper's 0.01 M rounding);
//! - `KdGtm` (no GLFM) predicts the mean of M_l and M_g, so the GTM head is trained.

use fathom_autograd::{no_grad, Var};
use fathom_nn::layers::{Activation, Conv2d, Sequential};
use fathom_nn::loss::{mae_kd_loss, rmse, silog, KdOptions, SilogOptions};
use fathom_nn::{Forward, Module};
use fathom_tensor::ops::nn::{InterpMode, InterpTarget, Pool2dOptions};
use fathom_tensor::{Error, Result, Rng, Tensor};

use crate::guidedepth::GuideDepth;
use crate::kd_blocks::{bn, conv};
use crate::uwdepth::UwDepth;

/// The teacher feature dimension D^T (UwDepth's 48 range-attention maps).
pub const TEACHER_DIM: usize = 48;
/// The student feature width D^S of GTM and GLFM **[ours]**.
pub const STUDENT_DIM: usize = 32;
/// α of eq. 7 (Table II: 0.2 is best).
pub const DEFAULT_ALPHA: f64 = 0.2;
/// Smallest depth a student predicts at evaluation (m) **[ours]**.
pub const EVAL_MIN_DEPTH: f32 = 0.1;

/// The rows of the paper's ablation (Table I).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KdVariant {
    /// GuideDepth alone (5.83 M).
    Baseline,
    /// "+ KD": the teacher features distilled directly into GuideDepth (5.83 M).
    Kd,
    /// "+ KD-GTM": distillation through the GTM (paper: 6.03 M).
    KdGtm,
    /// "+ KD-GTM + GLFM" (ours in the paper: 6.16 M).
    KdGtmGlfm,
}

impl KdVariant {
    /// True when the variant is trained with the KD term of eq. 7.
    pub fn distils(self) -> bool {
        self != KdVariant::Baseline
    }
}

/// What GTM and GLFM read (docs/models/kd_student.md, "Module inputs").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum KdInputs {
    /// GTM reads GuideDepth's `up_2` output (16×H/2×W/2, downsampled ×2 by a Conv3×3 s2), GLFM
    /// reads cat[RGB, M_l, M_g] (5×H×W, downsampled ×2) and its M_f is upsampled ×2 **[ours]**:
    /// the modules of the published tables (docs/results/kd_underwater.md).
    #[default]
    Taps,
    /// The paper's (Fig. 2, eqs. 3–6): GTM reads the RGB image and GLFM cat[M_l, M_g], each
    /// brought to H/4 by one downsample layer (a Conv4×4 s4 · BN · ReLU **[ours]**) before the
    /// three 3×3 convs, so F_1 and F_2 are D^S×H/4×W/4; M_f is upsampled ×4.
    Paper,
}

impl KdInputs {
    /// The downsample layer that opens GTM's and GLFM's encoders: (kernel, stride, padding,
    /// scale back to the input size).
    fn downsample(self) -> (usize, usize, usize, f64) {
        match self {
            KdInputs::Taps => (3, 2, 1, 2.0),
            KdInputs::Paper => (4, 4, 0, 4.0),
        }
    }

    /// Input channels of (GTM, GLFM): (`up_2`'s 16, cat[RGB, M_l, M_g]'s 5) or (RGB's 3,
    /// cat[M_l, M_g]'s 2).
    fn channels(self) -> (usize, usize) {
        match self {
            KdInputs::Taps => (16, 5),
            KdInputs::Paper => (3, 2),
        }
    }
}

fn conv_bn_relu(
    c_in: usize,
    c_out: usize,
    (k, stride, pad): (usize, usize, usize),
    rng: &mut Rng,
) -> [Box<dyn Forward>; 3] {
    [
        Box::new(conv(c_in, c_out, k, stride, pad, false, rng)),
        Box::new(bn(c_out)),
        Box::new(Activation::Relu),
    ]
}

fn seq(layers: Vec<Box<dyn Forward>>) -> Sequential {
    layers
        .into_iter()
        .fold(Sequential::new(), Sequential::push_boxed)
}

/// The downsample layer of `inputs` (`Conv · BN · ReLU`) then `n` × `(Conv3×3 · BN · ReLU)`,
/// convs without bias (each is followed by a BN) **[ours]**; names `0, 1, 2, 3, …`.
fn encoder_stack(c_in: usize, c: usize, n: usize, inputs: KdInputs, rng: &mut Rng) -> Sequential {
    let (k, stride, pad, _) = inputs.downsample();
    let mut layers: Vec<Box<dyn Forward>> = conv_bn_relu(c_in, c, (k, stride, pad), rng).into();
    for _ in 0..n {
        layers.extend(conv_bn_relu(c, c, (3, 1, 1), rng));
    }
    seq(layers)
}

fn bilinear_up(x: &Var<f32>, s: f64) -> Result<Var<f32>> {
    x.interpolate(
        InterpTarget::Scale(s, s),
        InterpMode::Bilinear {
            align_corners: false,
        },
    )
}

fn softplus(x: &Var<f32>) -> Var<f32> {
    x.softplus(1.0, 20.0)
}

/// Global Transformation Module (seed Fig. 2(b), docs/models/kd_student.md): `encoder` = downsample + three 3×3
/// convs (F_1, D^S×H/4×W/4), `align` = Conv3×3 D^S→48 (bias, linear) giving the KD tap F_S
/// = F_g, `head` = Conv3×3 48→16 · ReLU · Conv1×1 16→1, then bilinear ×4 and softplus → M_g.
pub struct Gtm {
    /// `encoder.0` … `encoder.11`.
    pub encoder: Sequential,
    /// The alignment conv.
    pub align: Conv2d,
    /// `head.0` (3×3) and `head.2` (1×1).
    pub head: Sequential,
}

impl Gtm {
    /// GTM on the input of `inputs`: the 16 channels of `up_2` ([`KdInputs::Taps`]) or the 3 of
    /// the RGB image ([`KdInputs::Paper`]).
    pub fn new(inputs: KdInputs, rng: &mut Rng) -> Self {
        Gtm {
            encoder: encoder_stack(inputs.channels().0, STUDENT_DIM, 3, inputs, rng),
            align: conv(STUDENT_DIM, TEACHER_DIM, 3, 1, 1, true, rng),
            head: Sequential::new()
                .push(conv(TEACHER_DIM, 16, 3, 1, 1, true, rng))
                .push(Activation::Relu)
                .push(conv(16, 1, 1, 1, 0, true, rng)),
        }
    }

    /// Returns (F_S, M_g): N×48×H/4×W/4 features and N×1×H×W metres from N×c×H/2×W/2
    /// (`up_2`, [`KdInputs::Taps`]) or N×3×H×W (RGB, [`KdInputs::Paper`]).
    pub fn forward(&self, x: &Var<f32>) -> Result<(Var<f32>, Var<f32>)> {
        let f = self.align.forward(&self.encoder.forward(x)?)?;
        let m = softplus(&bilinear_up(&self.head.forward(&f)?, 4.0)?);
        Ok((f, m))
    }
}

impl Module for Gtm {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("encoder", &self.encoder);
        f("align", &self.align);
        f("head", &self.head);
    }
}

/// Global-Local Fusion Module (seed Fig. 2(c), docs/models/kd_student.md): on cat[RGB, M_l, M_g]
/// (5 channels, [`KdInputs::Taps`]) or cat[M_l, M_g] (2, [`KdInputs::Paper`]), downsample + three
/// 3×3 convs (D^S, F_2), a 3×3 regression conv → bilinear back to H×W · softplus = M_f; then the
/// final head on cat[M_l, M_g, M_f]: Conv3×3 3→16 · ReLU · Conv3×3 16→1 · softplus.
pub struct Glfm {
    /// What the module reads.
    pub inputs: KdInputs,
    /// `encoder.0` … `encoder.11`.
    pub encoder: Sequential,
    /// Conv3×3 D^S → 1 (bias).
    pub regress: Conv2d,
    /// `final_head.0` and `final_head.2`.
    pub final_head: Sequential,
}

impl Glfm {
    /// The GLFM of docs/models/kd_student.md with the inputs of `inputs`.
    pub fn new(inputs: KdInputs, rng: &mut Rng) -> Self {
        Glfm {
            inputs,
            encoder: encoder_stack(inputs.channels().1, STUDENT_DIM, 3, inputs, rng),
            regress: conv(STUDENT_DIM, 1, 3, 1, 1, true, rng),
            final_head: Sequential::new()
                .push(conv(3, 16, 3, 1, 1, true, rng))
                .push(Activation::Relu)
                .push(conv(16, 1, 3, 1, 1, true, rng)),
        }
    }

    /// Returns (M_f, ŷ) from the image and the local and global maps.
    pub fn forward(
        &self,
        rgb: &Var<f32>,
        local: &Var<f32>,
        global: &Var<f32>,
    ) -> Result<(Var<f32>, Var<f32>)> {
        let x = match self.inputs {
            KdInputs::Taps => Var::concat(&[rgb, local, global], 1)?,
            KdInputs::Paper => Var::concat(&[local, global], 1)?,
        };
        let h = self.regress.forward(&self.encoder.forward(&x)?)?;
        let fused = softplus(&bilinear_up(&h, self.inputs.downsample().3)?);
        let composite = Var::concat(&[local, global, &fused], 1)?;
        let y = softplus(&self.final_head.forward(&composite)?);
        Ok((fused, y))
    }
}

impl Module for Glfm {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("encoder", &self.encoder);
        f("regress", &self.regress);
        f("final_head", &self.final_head);
    }
}

/// The outputs of [`KdStudent::forward_all`].
pub struct StudentOutput {
    /// The prediction ŷ, N×1×H×W metres (unclamped; see [`clamp_eval`]).
    pub depth: Var<f32>,
    /// M_l = softplus(GuideDepth output).
    pub local: Var<f32>,
    /// M_g (GTM variants).
    pub global: Option<Var<f32>>,
    /// M_f (GLFM variant).
    pub fused: Option<Var<f32>>,
    /// The KD tap F_S, N×48×H/4×W/4 (all variants but the baseline).
    pub kd_features: Option<Var<f32>>,
}

/// The student network of one [`KdVariant`]. State names: `guidedepth.*` (GuideDepth's own
/// names below it), `kd_align.*`, `gtm.*`, `glfm.*`.
pub struct KdStudent {
    /// The variant.
    pub variant: KdVariant,
    /// What GTM and GLFM read.
    pub inputs: KdInputs,
    /// GuideDepth (C0 = 64).
    pub guidedepth: GuideDepth,
    /// `Kd` only: 1×1 conv 32→48 on `up_1`'s output.
    pub kd_align: Option<Conv2d>,
    /// `KdGtm` and `KdGtmGlfm`.
    pub gtm: Option<Gtm>,
    /// `KdGtmGlfm`.
    pub glfm: Option<Glfm>,
}

impl KdStudent {
    /// The student of `variant` with GuideDepth (not GuideDepth-S) and the modules of the
    /// published tables ([`KdInputs::Taps`]), randomly initialised.
    pub fn new(variant: KdVariant, rng: &mut Rng) -> Self {
        Self::with_inputs(variant, KdInputs::Taps, rng)
    }

    /// The student of `variant` whose GTM and GLFM read `inputs`, randomly initialised.
    pub fn with_inputs(variant: KdVariant, inputs: KdInputs, rng: &mut Rng) -> Self {
        let guidedepth = GuideDepth::new(rng);
        let kd_align =
            (variant == KdVariant::Kd).then(|| conv(32, TEACHER_DIM, 1, 1, 0, true, rng));
        let gtm = matches!(variant, KdVariant::KdGtm | KdVariant::KdGtmGlfm)
            .then(|| Gtm::new(inputs, rng));
        let glfm = (variant == KdVariant::KdGtmGlfm).then(|| Glfm::new(inputs, rng));
        KdStudent {
            variant,
            inputs,
            guidedepth,
            kd_align,
            gtm,
            glfm,
        }
    }

    /// All maps of the student for N×3×H×W RGB in [0, 1] (H, W multiples of 8).
    pub fn forward_all(&self, x: &Var<f32>) -> Result<StudentOutput> {
        let gd = &self.guidedepth;
        let taps = gd.forward_taps(x)?;
        let local = softplus(&taps.up_3);
        let mut out = StudentOutput {
            depth: local.clone(),
            local,
            global: None,
            fused: None,
            kd_features: None,
        };
        if let Some(a) = &self.kd_align {
            out.kd_features = Some(a.forward(&taps.up_1)?);
        }
        if let Some(gtm) = &self.gtm {
            let (f, m) = match self.inputs {
                KdInputs::Taps => gtm.forward(&taps.up_2)?,
                KdInputs::Paper => gtm.forward(x)?,
            };
            out.kd_features = Some(f);
            out.depth = out.local.add(&m)?.mul_scalar(0.5);
            out.global = Some(m);
        }
        if let Some(glfm) = &self.glfm {
            let global = out.global.as_ref().expect("GLFM comes with GTM");
            let (fused, y) = glfm.forward(x, &out.local, global)?;
            out.fused = Some(fused);
            out.depth = y;
        }
        Ok(out)
    }
}

impl Module for KdStudent {
    fn children(&self, f: &mut dyn FnMut(&str, &dyn Module)) {
        f("guidedepth", &self.guidedepth);
        if let Some(a) = &self.kd_align {
            f("kd_align", a);
        }
        if let Some(g) = &self.gtm {
            f("gtm", g);
        }
        if let Some(g) = &self.glfm {
            f("glfm", g);
        }
    }
}

impl Forward for KdStudent {
    /// The prediction ŷ (metres, unclamped).
    fn forward(&self, x: &Var<f32>) -> Result<Var<f32>> {
        Ok(self.forward_all(x)?.depth)
    }
}

/// The evaluation-time clamp to [0.1 m, `max_depth`] **[ours]**: `max_depth` is the evaluation
/// protocol's cap (12 m for FLSea), which also caps the teacher's predictions, so teacher and
/// students are scored under one range.
pub fn clamp_eval(depth: &Tensor<f32>, max_depth: f32) -> Tensor<f32> {
    let hi = max_depth.max(EVAL_MIN_DEPTH);
    depth.map(move |d| d.clamp(EVAL_MIN_DEPTH, hi))
}

/// Which UwDepth activation is the teacher feature F_T (docs/models/kd_student.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TeacherTap {
    /// The range-attention maps R (default).
    #[default]
    RangeMaps,
    /// The mViT input M = cat[decoder, prior].
    MvitInput,
}

/// F_T: runs the frozen teacher in evaluation mode without a graph and returns the tapped
/// N×48×H_T/2×W_T/2 features (the module is switched to eval mode and left there).
pub fn teacher_features(
    teacher: &UwDepth,
    rgb: &Tensor<f32>,
    prior: &Tensor<f32>,
    tap: TeacherTap,
) -> Result<Tensor<f32>> {
    teacher.set_training(false);
    no_grad(|| {
        let out = teacher.forward(&Var::constant(rgb.clone()), &Var::constant(prior.clone()))?;
        Ok(match tap {
            TeacherTap::RangeMaps => out.range_attention_maps.value().clone(),
            TeacherTap::MvitInput => out.mvit_input.value().clone(),
        })
    })
}

/// The pools that bring F_T (N×C×h_T×w_T) and F_S (N×C×h_S×w_S) to the same cells (docs/models/kd_student.md):
/// the student is pooled k2/s2 and the teacher by `2·h_T/h_S` (4 for a 480×640 teacher and a
/// 480×640 student). The ratio must be an integer, equal in both dimensions.
pub fn kd_pool_options(teacher: &[usize], student: &[usize]) -> Result<KdOptions> {
    if teacher.len() != 4 || student.len() != 4 || teacher[1] != student[1] {
        return Err(Error::mismatch(
            "kd_pool_options",
            teacher,
            student,
            "teacher and student features must be N×C×H×W with the same C",
        ));
    }
    let (th, tw, sh, sw) = (teacher[2], teacher[3], student[2], student[3]);
    let ok = sh % 2 == 0 && sw % 2 == 0 && sh > 0 && sw > 0;
    let (ch, cw) = (sh / 2, sw / 2);
    if !ok || th % ch != 0 || tw % cw != 0 || th / ch != tw / cw {
        return Err(Error::mismatch(
            "kd_pool_options",
            teacher,
            student,
            "the teacher map must be an integer multiple of half the student map in both dimensions",
        ));
    }
    let k = th / ch;
    Ok(KdOptions {
        teacher_pool: Pool2dOptions::new(k),
        student_pool: Pool2dOptions::new(2),
    })
}

/// The terms of eq. 7.
pub struct KdLoss {
    /// L = 0.3·RMSE + 0.7·SILog + α·L_KD.
    pub total: Var<f32>,
    /// RMSE (eq. 5) over valid pixels.
    pub rmse: Var<f32>,
    /// SILog (eq. 6; UwDepth's λ = 0.85, β = 10).
    pub silog: Var<f32>,
    /// L_KD (eq. 3), if a teacher was given.
    pub kd: Option<Var<f32>>,
}

/// The training loss of eq. 7: `L = λ1·L_RMSE + λ2·L_SILog + α·L_kd` with λ1 = 0.3, λ2 = 0.7
/// (eq. 4), over the pixels where `target > 0` (or `mask`). `kd` is (F_T, F_S); F_T is a
/// constant, and the pooling comes from [`kd_pool_options`].
pub fn kd_training_loss(
    pred: &Var<f32>,
    target: &Tensor<f32>,
    mask: Option<&Tensor<f32>>,
    kd: Option<(&Tensor<f32>, &Var<f32>)>,
    alpha: f64,
) -> Result<KdLoss> {
    let valid;
    let mask = match mask {
        Some(m) => m,
        None => {
            valid = target.map(|d| if d > 0.0 { 1.0 } else { 0.0 });
            &valid
        }
    };
    let r = rmse(pred, target, Some(mask))?;
    let s = silog(pred, target, Some(mask), &SilogOptions::uwdepth())?;
    let mut total = r.mul_scalar(0.3).add(&s.mul_scalar(0.7))?;
    let kd_term = match kd {
        Some((ft, fs)) => {
            let opts = kd_pool_options(ft.shape(), fs.shape())?;
            let l = mae_kd_loss(&Var::constant(ft.clone()), fs, &opts)?;
            total = total.add(&l.mul_scalar(alpha as f32))?;
            Some(l)
        }
        None => None,
    };
    Ok(KdLoss {
        total,
        rmse: r,
        silog: s,
        kd: kd_term,
    })
}
