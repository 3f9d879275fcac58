//! `fathom eval`: a run's best weights, a weights file, or predictions made elsewhere, with the
//! metrics of the chosen protocol as a table or JSON.

use std::path::{Path, PathBuf};

use fathom::data::io::read_depth_png;
use fathom::data::Split;
use fathom::experiment::data::{crop_of, protocol, CROPS, PROTOCOLS};
use fathom::experiment::zoo::scores_aligned;
use fathom::experiment::{evaluate_run, evaluate_weights, ExperimentConfig};
use fathom::nn::metrics::{
    align_disparity_to_depth, EvalOptions, MetricAccumulator, MetricSummary,
};
use fathom::tensor::{Error, Result, Tensor};
use serde_json::json;

use super::common::one_of;
use super::tensors::TensorFile;

/// Arguments of `fathom eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A run folder: evaluates its best weights on its data.
    #[arg(long, conflicts_with_all = ["weights", "config", "pred", "gt"])]
    run: Option<PathBuf>,
    /// A weights file (with --config for the model and data).
    #[arg(long, requires = "config", conflicts_with_all = ["pred", "gt"])]
    weights: Option<PathBuf>,
    /// The configuration that goes with --weights.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override a config key (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Split of the run's or the config's data.
    #[arg(long, default_value = "val", value_parser = one_of(["val", "test"]))]
    split: String,
    /// Predictions made elsewhere: safetensors with tensor `depth` (N×1×H×W or H×W), or a
    /// 16-bit PNG.
    #[arg(long, requires = "gt")]
    pred: Option<PathBuf>,
    /// Ground truth for --pred, same formats.
    #[arg(long)]
    gt: Option<PathBuf>,
    /// Score after per-image scale-and-shift alignment to the ground truth's disparity, floored
    /// at 1/cap and inverted to metres — how seed 003 scores MiDaS. With --pred, the prediction
    /// is relative inverse depth (MiDaS's output; safetensors `disparity` or `depth`); with
    /// --run/--weights, the model's metric prediction is aligned (`model.align`).
    #[arg(long)]
    align: bool,
    /// The depth cap of --align with --pred, metres (default: the protocol's maximum depth, 80
    /// for kitti). With --run/--weights the cap is the protocol's maximum depth (for
    /// midas-small, its model.max_depth when set).
    #[arg(long, requires_all = ["align", "pred"])]
    depth_cap: Option<f64>,
    /// Optional validity mask (safetensors `mask` or PNG, non-zero = valid).
    #[arg(long)]
    mask: Option<PathBuf>,
    /// Protocol for --pred (caps, clipping, δ thresholds).
    #[arg(long, default_value = "nyu", value_parser = one_of(PROTOCOLS))]
    protocol: String,
    /// Evaluation crop: auto (for --pred, the protocol's benchmark crop: Garg's for kitti,
    /// Eigen's for nyu, none otherwise; with --run/--weights, `data.crop`), garg, eigen,
    /// guidedepth (NYU, GuidedDecoding's) or none.
    #[arg(long, value_parser = one_of(CROPS))]
    crop: Option<String>,
    /// Metres per unit of 16-bit PNG inputs (default: 1/256 for kitti, 1/1000 otherwise).
    #[arg(long)]
    png_scale: Option<f32>,
    /// Also score only the ground truth below each of these depths, metres (comma-separated;
    /// UwDepth reports `--ranges 5,1`); predictions are clipped as in the whole range.
    #[arg(long, value_delimiter = ',')]
    ranges: Vec<f64>,
    /// Also print the median over images of each per-image metric (UwDepth reports both).
    #[arg(long)]
    median: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

/// The metrics of one depth range: `below = None` is the protocol's whole range.
struct Block<'a> {
    below: Option<f64>,
    summary: &'a MetricSummary,
}

fn named(
    m: &Option<fathom::nn::metrics::DepthMetrics>,
) -> serde_json::Map<String, serde_json::Value> {
    m.as_ref()
        .map(|m| m.named().into_iter().map(|(k, v)| (k, json!(v))).collect())
        .unwrap_or_default()
}

/// Prints the per-image means (and medians with `median`) of each block: one JSON object, or a
/// table per block.
fn print_metrics(title: &str, crop: &str, blocks: &[Block], median: bool, json_out: bool) {
    if json_out {
        // One range: its image count, means and (with `median`) medians.
        let section = |s: &MetricSummary| {
            let mut v = json!({"images": s.images, "metrics": named(&s.image_mean)});
            if median {
                v["median"] = json!(named(&s.image_median));
            }
            v
        };
        let mut v = section(blocks[0].summary);
        v["what"] = json!(title);
        v["crop"] = json!(crop);
        if blocks.len() > 1 {
            v["ranges"] = blocks[1..]
                .iter()
                .map(|b| {
                    let mut r = section(b.summary);
                    r["below"] = json!(b.below);
                    r
                })
                .collect();
        }
        println!("{v}");
        return;
    }
    println!("{title} (crop {crop})");
    for b in blocks {
        let label = match b.below {
            None => "all depths".to_string(),
            Some(d) => format!("depth < {d} m"),
        };
        println!(
            "{label} ({} images){}",
            b.summary.images,
            if median { ": mean, median" } else { "" }
        );
        let means = b
            .summary
            .image_mean
            .as_ref()
            .map(|m| m.named())
            .unwrap_or_default();
        let medians = b
            .summary
            .image_median
            .as_ref()
            .map(|m| m.named())
            .unwrap_or_default();
        for (i, (k, v)) in means.iter().enumerate() {
            match medians.get(i) {
                Some((_, m)) if median => println!("  {k:<13} {v:.5}  {m:.5}"),
                _ => println!("  {k:<13} {v:.5}"),
            }
        }
    }
}

/// Reads a depth map from safetensors (`name`) or a PNG (`scale`), as `N×1×H×W`.
fn read_map(path: &Path, name: &str, scale: f32) -> Result<Tensor<f32>> {
    let t = if path.extension().is_some_and(|e| e == "png") {
        read_depth_png(path, scale)?.0
    } else {
        let f = TensorFile::open(path)?;
        f.get(if f.has(name) { name } else { "depth" })?
    };
    match t.shape().len() {
        2 => t.reshape(&[1, 1, t.shape()[0], t.shape()[1]]),
        3 => t.reshape(&[1, t.shape()[0], t.shape()[1], t.shape()[2]]),
        4 => Ok(t),
        _ => Err(Error::invalid(
            "eval",
            format!(
                "{}: depth of shape {:?} is not a map",
                path.display(),
                t.shape()
            ),
        )),
    }
}

/// Runs `fathom eval`.
pub fn run(a: Args) -> Result<()> {
    let split = Split::parse(&a.split).ok_or_else(|| {
        Error::invalid(
            "eval",
            format!("unknown --split {:?}; use val or test", a.split),
        )
    })?;
    if let (Some(pred), Some(gt)) = (&a.pred, &a.gt) {
        let mut d = ExperimentConfig::default().data;
        d.protocol = a.protocol.clone();
        let (_, mut opts): (String, EvalOptions) = protocol(&d)?;
        opts.crop = crop_of(&a.protocol, a.crop.as_deref().unwrap_or("auto"), false)?;
        let scale = a.png_scale.unwrap_or(if a.protocol == "kitti" {
            1.0 / 256.0
        } else {
            1e-3
        });
        let p = read_map(pred, if a.align { "disparity" } else { "depth" }, scale)?;
        let g = read_map(gt, "depth", scale)?;
        let m = match &a.mask {
            Some(mp) => Some(read_map(mp, "mask", 1.0)?.map(|v| if v != 0.0 { 1.0 } else { 0.0 })),
            None => None,
        };
        if p.shape() != g.shape() {
            return Err(Error::invalid(
                "eval",
                format!(
                    "prediction {:?} and ground truth {:?} differ in shape",
                    p.shape(),
                    g.shape()
                ),
            ));
        }
        let p = if a.align {
            let cap = a.depth_cap.unwrap_or(opts.max_depth);
            align_disparity_to_depth(&p, &g, m.as_ref(), cap)
                .map_err(|e| Error::invalid("eval", format!("{}: {e}", pred.display())))?
        } else {
            p
        };
        let opts_crop = opts.crop.name();
        let mut summaries = vec![];
        for below in std::iter::once(None).chain(a.ranges.iter().map(|&r| Some(r))) {
            let o = match below {
                Some(r) => opts.clone().below(r),
                None => opts.clone(),
            };
            let mut acc = MetricAccumulator::new(o);
            acc.add_batch(&p, &g, m.as_ref())?;
            summaries.push((below, acc.summary()));
        }
        let blocks: Vec<Block> = summaries
            .iter()
            .map(|(below, summary)| Block {
                below: *below,
                summary,
            })
            .collect();
        print_metrics(
            &format!(
                "{} protocol{}",
                a.protocol,
                if a.align {
                    ", scale-and-shift aligned"
                } else {
                    ""
                }
            ),
            opts_crop,
            &blocks,
            a.median,
            a.json,
        );
        return Ok(());
    }
    let say = |m: &str| eprintln!("{m}");
    let mut set = a.set.clone();
    if let Some(c) = &a.crop {
        set.push(format!("data.crop={c}"));
    }
    if a.align {
        set.push("model.align=true".into());
    }
    let r = match (&a.run, &a.weights) {
        (Some(dir), _) => evaluate_run(dir, split, &set, &a.ranges, &say)?,
        (None, Some(w)) => evaluate_weights(
            ExperimentConfig::load(a.config.as_deref(), &set)?,
            w,
            split,
            &a.ranges,
            &say,
        )?,
        _ => {
            return Err(Error::invalid(
                "eval",
                "give --run RUN_DIR, or --weights W --config C, or --pred P --gt G",
            ))
        }
    };
    let mut blocks = vec![Block {
        below: None,
        summary: &r.evaluation.summary,
    }];
    blocks.extend(r.ranges.iter().map(|(d, e)| Block {
        below: Some(*d),
        summary: &e.summary,
    }));
    print_metrics(
        &format!(
            "{} on {} {} ({} protocol{})",
            r.config.model.name,
            r.config.data.dataset,
            a.split,
            r.protocol,
            if scores_aligned(&r.config.model) {
                ", scale-and-shift aligned"
            } else {
                ""
            }
        ),
        &r.crop,
        &blocks,
        a.median,
        a.json,
    );
    Ok(())
}
