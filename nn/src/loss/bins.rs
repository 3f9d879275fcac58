//! The adaptive-bins chamfer loss (AdaBins `BinsChamferLoss`; UwDepth `ChamferDistanceLoss`).

use fathom_autograd::{BackwardCtx, Op, Var};
use fathom_tensor::{ensure, Float, Result, Tensor};

use super::prepare_mask;

/// Parameters of [`bins_chamfer_loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChamferOptions {
    /// Divide each image's target depths and bin centres by its maximum valid target depth
    /// (UwDepth's `scale_invariant=True`); the divisor is a constant.
    pub normalize_by_max: bool,
    /// Output factor (UwDepth multiplies by 10; AdaBins weighs the loss outside, by 0.1).
    pub scale: f64,
}

impl ChamferOptions {
    /// UwDepth: normalised by the per-image max valid depth, ×10.
    pub fn uwdepth() -> Self {
        ChamferOptions {
            normalize_by_max: true,
            scale: 10.0,
        }
    }
    /// AdaBins (pytorch3d `chamfer_distance`): raw depths, ×1.
    pub fn adabins() -> Self {
        ChamferOptions {
            normalize_by_max: false,
            scale: 1.0,
        }
    }
}

/// Index in the ascending `sorted` of the value nearest to `v` (the lower one on a tie).
fn nearest(sorted: &[f64], v: f64) -> usize {
    let i = sorted.partition_point(|&s| s < v);
    if i == 0 {
        0
    } else if i == sorted.len() {
        sorted.len() - 1
    } else if (v - sorted[i - 1]) <= (sorted[i] - v) {
        i - 1
    } else {
        i
    }
}

/// Backward of the chamfer loss: the gradient w.r.t. the centres for a unit upstream gradient is
/// computed in the forward pass (it needs the nearest-neighbour assignments anyway).
struct ChamferOp<T: Float> {
    grad: Tensor<T>,
}

impl<T: Float> Op<T> for ChamferOp<T> {
    fn name(&self) -> &'static str {
        "bins_chamfer_loss"
    }
    fn backward(&self, _ctx: &BackwardCtx<T>, g: &Tensor<T>) -> Result<Vec<Option<Tensor<T>>>> {
        Ok(vec![Some(self.grad.mul_scalar(g.item()?))])
    }
}

/// Bidirectional chamfer distance between each image's bin centres `c` (N×B) and its valid target
/// depths `t` (`target` N×…, e.g. N×1×H×W; `mask` broadcasts to it):
///
/// `L = scale · (1/N') Σ_images [ (1/B) Σ_j min_k (c_j − t_k)² + (1/M) Σ_k min_j (t_k − c_j)² ]`
///
/// with `M` the image's number of valid pixels, both sets divided by the image's max valid depth
/// when `normalize_by_max`, and `N'` the number of images with at least one valid pixel (UwDepth
/// divides by the batch size N and gives NaN for an image without valid pixels; here such images
/// are skipped, and a batch without any valid pixel gives exactly 0). Nearest neighbours come
/// from sorted arrays (O((B + M) log M)); an exact tie between two different neighbours takes the
/// lower one (PyTorch's `amin` would split the gradient between them).
pub fn bins_chamfer_loss<T: Float>(
    centers: &Var<T>,
    target: &Tensor<T>,
    mask: Option<&Tensor<T>>,
    opts: &ChamferOptions,
) -> Result<Var<T>> {
    ensure!(
        centers.shape().len() == 2,
        "bins_chamfer_loss",
        "bin centres must be N×B, got {:?}",
        centers.shape()
    );
    let (n, b) = (centers.shape()[0], centers.shape()[1]);
    ensure!(
        b > 0 && !target.shape().is_empty() && target.shape()[0] == n,
        "bins_chamfer_loss",
        "target {:?} must have the batch size of the centres {:?}",
        target.shape(),
        centers.shape()
    );
    let (m, _) = prepare_mask("bins_chamfer_loss", mask, target.shape())?;
    let per = target.numel() / n.max(1);
    let cv = centers.value().data();
    let mut grad = vec![0.0f64; n * b];
    let mut total = 0.0f64;
    let mut used = 0usize;
    for i in 0..n {
        let mut t: Vec<f64> = target.data()[i * per..(i + 1) * per]
            .iter()
            .zip(&m.data()[i * per..(i + 1) * per])
            .filter(|(_, &mm)| mm != T::ZERO)
            .map(|(&v, _)| v.to_f64())
            .collect();
        if t.is_empty() {
            continue;
        }
        used += 1;
        let s = if opts.normalize_by_max {
            t.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        } else {
            1.0
        };
        t.iter_mut().for_each(|v| *v /= s);
        t.sort_by(|a, c| a.total_cmp(c));
        let c: Vec<f64> = cv[i * b..(i + 1) * b]
            .iter()
            .map(|v| v.to_f64() / s)
            .collect();
        let mut cs: Vec<(f64, usize)> = c.iter().cloned().zip(0..).collect();
        cs.sort_by(|a, c| a.0.total_cmp(&c.0));
        let csorted: Vec<f64> = cs.iter().map(|x| x.0).collect();
        let gi = &mut grad[i * b..(i + 1) * b];
        // Centres → nearest target.
        let (bf, mf) = (b as f64, t.len() as f64);
        for (j, &cj) in c.iter().enumerate() {
            let d = cj - t[nearest(&t, cj)];
            total += d * d / bf;
            gi[j] += 2.0 * d / bf;
        }
        // Targets → nearest centre.
        for &tk in &t {
            let j = cs[nearest(&csorted, tk)].1;
            let d = c[j] - tk;
            total += d * d / mf;
            gi[j] += 2.0 * d / mf;
        }
        // d(c/s)/dc = 1/s.
        gi.iter_mut().for_each(|v| *v /= s);
    }
    let f = opts.scale / used.max(1) as f64;
    let value = Tensor::scalar(T::from_f64(total * f));
    let grad = Tensor::from_vec(
        grad.into_iter().map(|v| T::from_f64(v * f)).collect(),
        &[n, b],
    )?;
    Ok(Var::from_op(ChamferOp { grad }, &[centers], value))
}
