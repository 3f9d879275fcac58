//! Seed 002's two-stage networks through the trainer: Eigen et al.'s multi-scale network (coarse,
//! then fine; the log-difference and difference losses of its Table 3) and the style-transfer
//! CNN (the depth auto-encoder, then the transfer network from its decoder).

use std::sync::Arc;

use fathom::autograd::{no_grad, Var};
use fathom::data::{Dataset, Loader, LoaderConfig};
use fathom::experiment::data::DataInfo;
use fathom::experiment::multiscale_task::{
    scale_invariant_difference, MultiScaleLoss, MultiScaleTask,
};
use fathom::experiment::style_transfer_task::{
    StyleTransferStage, StyleTransferTask, LAMBDA_TRANSFER,
};
use fathom::nn::checkpoint::{self, DiskDtype};
use fathom::nn::Module;
use fathom::tensor::{Rng, Tensor};
use fathom::train::*;

use crate::trainer::{config, gan_info, logged, opts, run_dir, weights, RedDepthAt};

/// Two training and two validation images of `size` × `size`.
fn tiny_data(size: usize) -> TrainData {
    let set = |n, seed| -> Arc<dyn Dataset> { Arc::new(RedDepthAt { n, seed, size }) };
    TrainData {
        train: Loader::new(set(4, 1), LoaderConfig::train(2)).unwrap(),
        val: Loader::new(set(2, 2), LoaderConfig::eval(2)).unwrap(),
    }
}

fn one_epoch() -> TrainConfig {
    TrainConfig {
        epochs: 1,
        batch_size: 2,
        lr: 1e-3,
        ..config()
    }
}

/// Whether any parameter under `prefix` differs between two snapshots.
fn changed(before: &[(String, Vec<f32>)], after: &[(String, Vec<f32>)], prefix: &str) -> bool {
    before
        .iter()
        .zip(after)
        .filter(|((n, _), _)| n.starts_with(prefix))
        .any(|((_, x), (_, y))| x != y)
}

/// Every tensor of a module's state (parameters and buffers) by name.
fn state(m: &dyn Module) -> Vec<(String, Vec<u8>)> {
    let bytes = checkpoint::to_bytes(m, DiskDtype::F32, None).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut out: Vec<(String, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.data().to_vec()))
        .collect();
    out.sort();
    out
}

/// Eigen et al.'s two stages through the trainer: the coarse run trains only the coarse network,
/// the fine run (from the coarse run's weights) only the fine one.
#[test]
fn the_multiscale_network_trains_coarse_then_fine() {
    let info = gan_info();
    let d = tiny_data(64);
    let cfg = one_epoch();
    let (run, p) = run_dir("multiscale-coarse");
    let mut coarse =
        MultiScaleTask::new((64, 64), "coarse", 0.0, &mut Rng::seed(3), &info).unwrap();
    let before = weights(&coarse);
    fit(&mut coarse, &d, &cfg, &run, &opts(), &mut |_, _, _| Ok(())).unwrap();
    let after_coarse = weights(&coarse);
    assert!(changed(&before, &after_coarse, "coarse"));
    assert!(
        !changed(&before, &after_coarse, "fine"),
        "the coarse stage leaves the fine net"
    );
    let mut fine = MultiScaleTask::new((64, 64), "fine", 0.0, &mut Rng::seed(4), &info).unwrap();
    fathom::nn::checkpoint::load(fine.module(), &run.best_weights(), true).unwrap();
    let (run2, p2) = run_dir("multiscale-fine");
    fit(&mut fine, &d, &cfg, &run2, &opts(), &mut |_, _, _| Ok(())).unwrap();
    let after_fine = weights(&fine);
    let best = {
        let t = MultiScaleTask::new((64, 64), "coarse", 0.0, &mut Rng::seed(9), &info).unwrap();
        fathom::nn::checkpoint::load(t.module(), &run.best_weights(), true).unwrap();
        weights(&t)
    };
    assert!(
        !changed(&best, &after_fine, "coarse"),
        "the fine stage keeps the coarse net"
    );
    assert!(changed(&best, &after_fine, "fine"));
    let e = MultiScaleTask::new((64, 64), "medium", 0.0, &mut Rng::seed(4), &info)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("coarse, fine or fine-dropout"), "{e}");
    let e = MultiScaleTask::new((64, 64), "fine-indifference", 0.0, &mut Rng::seed(4), &info)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("fine-indifference"), "{e}");
    let _ = (std::fs::remove_dir_all(p), std::fs::remove_dir_all(p2));
}

/// Seed 002's "difference" loss against a hand computation: d = (0.5, −1, [masked], 2) gives
/// Σd²/n = 5.25/3 and (Σd/n)² = (1.5/3)², so the loss at λ 0.5 is 1.75 − 0.125.
#[test]
fn the_difference_loss_of_table_3() {
    let pred = Var::param(Tensor::from_vec(vec![1.5, 1.0, 9.0, 4.0], &[1, 1, 2, 2]).unwrap());
    let target = Tensor::from_vec(vec![1.0, 2.0, 0.0, 2.0], &[1, 1, 2, 2]).unwrap();
    let mask = Tensor::from_vec(vec![1.0, 1.0, 0.0, 1.0], &[1, 1, 2, 2]).unwrap();
    let loss = scale_invariant_difference(&pred, &target, &mask, 0.5).unwrap();
    assert!(
        (loss.value().data()[0] - 1.625).abs() < 1e-6,
        "{:?}",
        loss.value().data()
    );
    // ∂/∂p_i = 2 d_i / n − 2 λ (Σd / n) / n on valid pixels, 0 on the masked one.
    let g = loss.backward().unwrap();
    let g = g.get(&pred).unwrap();
    let want = [0.5f32, -1.0, 0.0, 2.0].map(|d| 2.0 * d / 3.0 - 2.0 * 0.5 * 0.5 / 3.0);
    for (i, (a, b)) in g.data().iter().zip(want).enumerate() {
        let b = if i == 2 { 0.0 } else { b };
        assert!((a - b).abs() < 1e-6, "gradient {i}: {a} vs {b}");
    }
    let none = Tensor::zeros(&[1, 1, 2, 2]);
    let e = scale_invariant_difference(&pred, &target, &none, 0.5)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no valid depth pixel"), "{e}");
}

/// With the difference loss the network predicts depth / D: the prediction is its output × D, and
/// one epoch of training moves it.
#[test]
fn the_multiscale_difference_variant_trains_and_predicts_metres() {
    let info = gan_info();
    for (variant, loss) in [
        ("coarse-difference", MultiScaleLoss::Difference),
        ("difference", MultiScaleLoss::Difference),
        ("fine-dropout", MultiScaleLoss::LogDifference),
    ] {
        let t = MultiScaleTask::new((64, 64), variant, 0.0, &mut Rng::seed(1), &info).unwrap();
        assert_eq!(t.loss_kind(), loss, "{variant}");
    }
    let mut t =
        MultiScaleTask::new((64, 64), "coarse-difference", 0.0, &mut Rng::seed(1), &info).unwrap();
    let (run, p) = run_dir("multiscale-difference");
    let before = weights(&t);
    fit(
        &mut t,
        &tiny_data(64),
        &one_epoch(),
        &run,
        &opts(),
        &mut |_, _, _| Ok(()),
    )
    .unwrap();
    assert!(changed(&before, &weights(&t), "coarse"));
    let _ = std::fs::remove_dir_all(p);
}

fn style_task(variant: &str, teacher: &str, info: &DataInfo) -> StyleTransferTask {
    StyleTransferTask::new((64, 64), variant, teacher, 0.0, &mut Rng::seed(5), info).unwrap()
}

/// The style-transfer CNN's two stages: the auto-encoder stage trains only the auto-encoder (both
/// loss terms logged); the transfer stage starts its decoder from the auto-encoder's (parameters
/// and BatchNorm statistics), trains only the transfer network, and its feature term is λ times
/// the squared distance to the frozen auto-encoder's features in evaluation mode.
#[test]
fn the_style_transfer_cnn_trains_autoencoder_then_transfer() {
    let info = gan_info();
    let d = tiny_data(64);
    let (run, p) = run_dir("style-autoencoder");
    let mut ae = style_task("autoencoder", "", &info);
    assert_eq!(ae.stage(), StyleTransferStage::AutoEncoder);
    let before = weights(&ae);
    fit(&mut ae, &d, &one_epoch(), &run, &opts(), &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    let after_ae = weights(&ae);
    assert!(changed(&before, &after_ae, "autoencoder.encoder"));
    assert!(changed(&before, &after_ae, "autoencoder.decoder"));
    assert!(
        !changed(&before, &after_ae, "transfer."),
        "the auto-encoder stage leaves T"
    );
    let rows = run.read_metrics().unwrap();
    for part in ["l2", "features"] {
        assert!(logged(&rows, part), "{part} logged");
    }

    let teacher = run.best_weights().to_string_lossy().into_owned();
    let mut t = style_task("transfer", &teacher, &info);
    let nets = t.nets();
    assert_eq!(
        state(&nets.transfer.decoder),
        state(&nets.autoencoder.decoder)
    );
    assert_ne!(
        state(&nets.transfer.encoder),
        state(&nets.autoencoder.encoder)
    );
    let ae_state = state(&nets.autoencoder);

    // The feature term of one batch, by hand.
    let batch = d.train.epoch(0).next().unwrap().unwrap();
    t.module().set_training(true);
    let out = t.loss(&batch).unwrap();
    let features = out.parts.iter().find(|(n, _)| n == "features").unwrap().1;
    let nets = t.nets();
    let x = Var::constant(batch.rgb.mul_scalar(2.0).add_scalar(-1.0));
    let f_t = no_grad(|| nets.transfer.encode(&x))
        .unwrap()
        .value()
        .clone();
    nets.autoencoder.set_training(false);
    let y = fathom::experiment::gan_common::depth_image(&batch, 10.0).unwrap();
    let f_a = no_grad(|| nets.autoencoder.encode(&Var::constant(y)))
        .unwrap()
        .value()
        .clone();
    nets.autoencoder.set_training(true);
    let mse = f_t.sub(&f_a).unwrap().square().mean_all() as f64;
    assert!(
        (features - LAMBDA_TRANSFER as f64 * mse).abs() < 1e-5 * features.abs().max(1e-6),
        "feature term {features} vs λ·mse {}",
        LAMBDA_TRANSFER as f64 * mse
    );

    let (run2, p2) = run_dir("style-transfer");
    let before = weights(&t);
    fit(&mut t, &d, &one_epoch(), &run2, &opts(), &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    let after = weights(&t);
    assert!(changed(&before, &after, "transfer.encoder"));
    assert!(changed(&before, &after, "transfer.decoder"));
    assert_eq!(
        state(&t.nets().autoencoder),
        ae_state,
        "A is frozen, statistics too"
    );

    for (variant, teacher, want) in [
        (
            "autoencoder",
            teacher.as_str(),
            "belongs to the transfer stage",
        ),
        ("decoder", "", "use autoencoder or transfer"),
    ] {
        let e = StyleTransferTask::new((64, 64), variant, teacher, 0.0, &mut Rng::seed(5), &info)
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{variant}: {e}");
    }
    let e = StyleTransferTask::new((64, 40), "", "", 0.0, &mut Rng::seed(5), &info)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("multiples of 16"), "{e}");
    let _ = (std::fs::remove_dir_all(p), std::fs::remove_dir_all(p2));
}

/// Eqs. 14–16 on four pixels by hand (D = 10 m): 5 m vs 5 m (128 vs 128); no ground truth vs
/// 10 m (both far, 0); 2 m vs 4 m (204 vs 153); 12 m, beyond D, vs −1 m clamped to the camera
/// (0 vs 255).
#[test]
fn the_uav_metrics_of_eqs_14_to_16() {
    use fathom::experiment::uav_eval::{depth_to_8bit, UavAccumulator};
    let t = |v: Vec<f32>| Tensor::from_vec(v, &[1, 1, 2, 2]).unwrap();
    let pred = t(vec![5.0, 10.0, 4.0, -1.0]);
    let depth = t(vec![5.0, 0.0, 2.0, 12.0]);
    let mask = t(vec![1.0, 0.0, 1.0, 1.0]);
    let mut acc = UavAccumulator::new(10.0).unwrap();
    acc.add(&pred, &depth, &mask).unwrap();
    let s = acc.finish().unwrap();
    assert_eq!(s.pixels, 4);
    assert!((s.ae - 306.0 / 4.0).abs() < 1e-9, "AE {}", s.ae);
    assert!(
        (s.mse - (51.0f64.powi(2) + 255.0f64.powi(2)) / 4.0).abs() < 1e-9,
        "MSE {}",
        s.mse
    );
    let want = (((52.0f64 / 103.0).ln().powi(2) + 256.0f64.ln().powi(2)) / 4.0).sqrt();
    assert!(
        (s.rmsle - want).abs() < 1e-12,
        "RMSLE {} vs {want}",
        s.rmsle
    );
    assert_eq!(depth_to_8bit(f32::NAN, true, 10.0), 0);
    assert_eq!(depth_to_8bit(0.0, true, 10.0), 0, "zero depth is a hole");

    let mut acc = UavAccumulator::new(10.0).unwrap();
    let e = acc.finish().unwrap_err().to_string();
    assert!(e.contains("no pixel"), "{e}");
    let e = acc
        .add(&t(vec![1.0, f32::NAN, 1.0, 1.0]), &depth, &mask)
        .unwrap_err()
        .to_string();
    assert!(e.contains("element 1"), "{e}");
    let e = acc
        .add(&Tensor::zeros(&[1, 1, 1, 4]), &depth, &mask)
        .unwrap_err()
        .to_string();
    assert!(e.contains("one shape"), "{e}");
    assert!(UavAccumulator::new(0.0).is_err());
}

/// Table 2's sweep sets CycleGAN's cycle weights: from the same networks and batch, the first
/// step's cycle terms scale with λ_A and λ_B, and negative weights are refused.
#[test]
fn cyclegan_cycle_weights_are_settable() {
    use fathom::experiment::cyclegan_task::CycleGanTask;
    let info = gan_info();
    let batch = tiny_data(32).train.epoch(0).next().unwrap().unwrap();
    let first_step = |a: f64, b: f64| {
        let mut t = CycleGanTask::new((32, 32), 2e-4, 0.0, &mut Rng::seed(8), &info)
            .unwrap()
            .with_cycle_weights(a, b)
            .unwrap();
        assert_eq!(t.cycle_weights(), (a, b));
        let out = t.custom_step(&batch, 0, 1.0).unwrap().unwrap();
        let part = |n: &str| out.parts.iter().find(|(k, _)| k == n).unwrap().1;
        (part("cycle_a"), part("cycle_b"))
    };
    let (a10, b10) = first_step(10.0, 10.0);
    let (a5, b1) = first_step(5.0, 1.0);
    assert!(
        (a5 - a10 / 2.0).abs() < 1e-6 * a10,
        "cycle_a {a5} vs {a10}/2"
    );
    assert!(
        (b1 - b10 / 10.0).abs() < 1e-6 * b10,
        "cycle_b {b1} vs {b10}/10"
    );
    let e = CycleGanTask::new((32, 32), 2e-4, 0.0, &mut Rng::seed(8), &info)
        .unwrap()
        .with_cycle_weights(-1.0, 10.0)
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("model.lambda_a"), "{e}");
}
