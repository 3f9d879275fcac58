//! Statistics of the synthetic scene generator and how hard it is for trivial predictors.
//!
//! For every scene kind: renders `N` training samples and `N/4` held-out samples, prints depth
//! statistics (min / median / mean / max of valid depth, valid fraction, sparse density), the
//! RMSE / AbsRel / δ1 on the held-out samples of three baselines fitted on the training samples
//! (constant = training median, per-row mean, per-pixel mean), the rendering throughput and a
//! digest of the training samples' bits (equal digests: bit-identical samples). Then
//! writes a contact sheet (per kind: RGB tiles with their colourised depth below).
//!
//! `cargo run --release --example synth_stats -- [N] [H] [W] [SHEET_PATH] [KINDS]`
//! (defaults: 200 240 320 docs/synth_contact_sheet.png, all kinds; KINDS is a comma-separated
//! list such as `driving,aerial`)

use std::time::Instant;

use fathom::data::synth::{render, SceneKind};
use fathom::data::viz::{colorize_depth, tile_grid, ColorMap};
use fathom::data::Sample;
use rayon::prelude::*;

/// Keeps freed tensor buffers for reuse (see `fathom::tensor::memory`).
#[global_allocator]
static ALLOC: fathom::tensor::memory::CachingAllocator = fathom::tensor::memory::CachingAllocator;

const SEED: u64 = 2024;
const HELD_OUT_OFFSET: u64 = 1_000_000;

/// Running depth statistics and baseline fits over the training samples.
struct Fit {
    h: usize,
    w: usize,
    subsample: Vec<f32>,
    min: f32,
    max: f32,
    sum: f64,
    count: u64,
    pixels: u64,
    sparse: u64,
    sparse_lower: u64,
    row_sum: Vec<f64>,
    row_cnt: Vec<u64>,
    px_sum: Vec<f64>,
    px_cnt: Vec<u64>,
    /// FNV-1a of the bits of every map of every sample added, in order.
    digest: u64,
}

/// FNV-1a over the bits of `values`, continuing from `h`.
fn fnv1a(mut h: u64, values: &[f32]) -> u64 {
    for v in values {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

impl Fit {
    fn new(h: usize, w: usize) -> Fit {
        Fit {
            h,
            w,
            subsample: Vec::new(),
            min: f32::INFINITY,
            max: 0.0,
            sum: 0.0,
            count: 0,
            pixels: 0,
            sparse: 0,
            sparse_lower: 0,
            row_sum: vec![0.0; h],
            row_cnt: vec![0; h],
            px_sum: vec![0.0; h * w],
            px_cnt: vec![0; h * w],
            digest: 0xcbf2_9ce4_8422_2325,
        }
    }

    fn add(&mut self, s: &Sample) {
        let d = s.depth.data();
        let m = s.mask.data();
        for t in [Some(&s.rgb), Some(&s.depth), Some(&s.mask)]
            .into_iter()
            .chain([
                s.sparse.as_ref(),
                s.raw_depth.as_ref(),
                s.object_mask.as_ref(),
            ])
            .flatten()
        {
            self.digest = fnv1a(self.digest, t.data());
        }
        self.pixels += d.len() as u64;
        for i in 0..d.len() {
            if m[i] > 0.5 {
                let v = d[i];
                self.min = self.min.min(v);
                self.max = self.max.max(v);
                self.sum += v as f64;
                if self.count % 7 == 0 {
                    self.subsample.push(v);
                }
                self.count += 1;
                self.row_sum[i / self.w] += v as f64;
                self.row_cnt[i / self.w] += 1;
                self.px_sum[i] += v as f64;
                self.px_cnt[i] += 1;
            }
        }
        if let Some(sp) = &s.sparse {
            for (i, &v) in sp.data().iter().enumerate() {
                if v > 0.0 {
                    self.sparse += 1;
                    if i / self.w >= self.h / 2 {
                        self.sparse_lower += 1;
                    }
                }
            }
        }
    }

    fn median(&mut self) -> f32 {
        self.subsample.sort_by(f32::total_cmp);
        self.subsample
            .get(self.subsample.len() / 2)
            .copied()
            .unwrap_or(1.0)
    }
}

/// Accumulated error metrics of one predictor.
#[derive(Default, Clone, Copy)]
struct Metrics {
    se: f64,
    abs_rel: f64,
    delta1: u64,
    n: u64,
}

impl Metrics {
    fn add(&mut self, pred: f32, gt: f32) {
        let p = pred.max(1e-3) as f64;
        let g = gt as f64;
        self.se += (p - g) * (p - g);
        self.abs_rel += (p - g).abs() / g;
        if (p / g).max(g / p) < 1.25 {
            self.delta1 += 1;
        }
        self.n += 1;
    }

    fn row(&self) -> (f64, f64, f64) {
        let n = self.n.max(1) as f64;
        (
            (self.se / n).sqrt(),
            self.abs_rel / n,
            self.delta1 as f64 / n,
        )
    }
}

/// CPU time (user + system, all threads) of this process in seconds, from `/proc/self/stat`
/// (Linux; assumes the usual 100 ticks per second). `None` elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

fn render_batch(kind: SceneKind, indices: &[u64], h: usize, w: usize) -> Vec<Sample> {
    indices
        .par_iter()
        .map(|&i| render(kind, SEED, i, h, w))
        .collect()
}

fn main() -> fathom::tensor::Result<()> {
    fathom::tensor::threads::init();
    let args: Vec<String> = std::env::args().collect();
    let n: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(200);
    let h: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(240);
    let w: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(320);
    let sheet = args
        .get(4)
        .cloned()
        .unwrap_or_else(|| "docs/synth_contact_sheet.png".into());
    let kinds: Vec<SceneKind> = match args.get(5) {
        Some(list) => list.split(',').filter_map(SceneKind::parse).collect(),
        None => SceneKind::ALL.to_vec(),
    };
    let held_out = (n / 4).max(1);
    println!(
        "synthetic data: {n} train + {held_out} held-out samples per kind at {h}x{w}, seed {SEED}, {} threads\n",
        rayon::current_num_threads()
    );
    println!("| kind | min | median | mean | max | valid | sparse (all / lower half) | samples/s (wall) | samples per CPU-s |");
    println!("|---|---|---|---|---|---|---|---|---|");
    let mut total_cpu = 0.0;
    let mut baselines = Vec::new();
    let mut digests = Vec::new();
    let mut total_time = 0.0;
    let mut total_samples = 0;
    for &kind in &kinds {
        let mut fit = Fit::new(h, w);
        let mut render_time = 0.0;
        let mut cpu_time = 0.0;
        let train: Vec<u64> = (0..n).collect();
        for chunk in train.chunks(16) {
            let (t0, c0) = (Instant::now(), cpu_seconds());
            let batch = render_batch(kind, chunk, h, w);
            render_time += t0.elapsed().as_secs_f64();
            if let (Some(a), Some(b)) = (c0, cpu_seconds()) {
                cpu_time += b - a;
            }
            for s in &batch {
                fit.add(s);
            }
        }
        let median = fit.median();
        let row_mean: Vec<f32> = (0..h)
            .map(|r| {
                if fit.row_cnt[r] > 0 {
                    (fit.row_sum[r] / fit.row_cnt[r] as f64) as f32
                } else {
                    median
                }
            })
            .collect();
        let px_mean: Vec<f32> = (0..h * w)
            .map(|i| {
                if fit.px_cnt[i] > 0 {
                    (fit.px_sum[i] / fit.px_cnt[i] as f64) as f32
                } else {
                    row_mean[i / w]
                }
            })
            .collect();
        let mut m = [Metrics::default(); 3];
        let test: Vec<u64> = (0..held_out).map(|i| HELD_OUT_OFFSET + i).collect();
        for chunk in test.chunks(16) {
            let (t0, c0) = (Instant::now(), cpu_seconds());
            let batch = render_batch(kind, chunk, h, w);
            render_time += t0.elapsed().as_secs_f64();
            if let (Some(a), Some(b)) = (c0, cpu_seconds()) {
                cpu_time += b - a;
            }
            for s in &batch {
                let (d, mk) = (s.depth.data(), s.mask.data());
                for i in 0..d.len() {
                    if mk[i] > 0.5 {
                        m[0].add(median, d[i]);
                        m[1].add(row_mean[i / w], d[i]);
                        m[2].add(px_mean[i], d[i]);
                    }
                }
            }
        }
        let count = (n + held_out) as f64;
        total_time += render_time;
        total_cpu += cpu_time;
        total_samples += n + held_out;
        let sparse = if fit.sparse > 0 {
            format!(
                "{:.2}% / {:.2}%",
                100.0 * fit.sparse as f64 / fit.pixels as f64,
                100.0 * fit.sparse_lower as f64 / (fit.pixels as f64 * 0.5)
            )
        } else {
            "-".into()
        };
        println!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1}% | {} | {:.0} | {:.0} |",
            kind.name(),
            fit.min,
            median,
            fit.sum / fit.count.max(1) as f64,
            fit.max,
            100.0 * fit.count as f64 / fit.pixels as f64,
            sparse,
            count / render_time,
            count / cpu_time.max(1e-9)
        );
        baselines.push((kind, m));
        digests.push((kind, fit.digest));
    }
    println!(
        "\nall kinds: {total_samples} samples in {total_time:.2} s wall = {:.0} samples/s; \
         {total_cpu:.2} CPU-s = {:.0} samples per CPU-second (load average {})\n",
        total_samples as f64 / total_time,
        total_samples as f64 / total_cpu.max(1e-9),
        std::fs::read_to_string("/proc/loadavg")
            .ok()
            .and_then(|l| l.split_whitespace().next().map(String::from))
            .unwrap_or_else(|| "?".into())
    );
    // Equal digests mean bit-identical samples: the check behind "bit for bit" claims about
    // renderer changes (the contact sheet and the statistics are too coarse to show an ulp).
    let list: Vec<String> = digests
        .iter()
        .map(|(k, d)| format!("{} {d:016x}", k.name()))
        .collect();
    println!(
        "digests of the training samples' bits (FNV-1a): {}\n",
        list.join(", ")
    );
    println!("held-out error of baselines fitted on the training samples:\n");
    println!("| kind | predictor | RMSE (m) | AbsRel | δ1 |");
    println!("|---|---|---|---|---|");
    for (kind, m) in &baselines {
        for (name, mm) in ["constant (median)", "per-row mean", "per-pixel mean"]
            .iter()
            .zip(m)
        {
            let (rmse, rel, d1) = mm.row();
            println!(
                "| {} | {name} | {rmse:.3} | {rel:.3} | {:.3} |",
                kind.name(),
                d1
            );
        }
    }
    // Contact sheet: per kind a row of RGB tiles and a row of their depth.
    let (th, tw, per) = (120, 160, 6);
    let mut tiles = Vec::new();
    for &kind in &kinds {
        let idx: Vec<u64> = (0..per as u64).map(|i| 500 + i).collect();
        let batch = render_batch(kind, &idx, th, tw);
        for s in &batch {
            tiles.push(s.rgb.clone());
        }
        for s in &batch {
            tiles.push(colorize_depth(
                &s.depth,
                Some(&s.mask),
                Some((0.0, kind.max_depth())),
                ColorMap::Turbo,
            )?);
        }
    }
    let grid = tile_grid(&tiles, per, 2, 1.0)?;
    if let Some(dir) = std::path::Path::new(&sheet).parent() {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .map_err(|e| fathom::tensor::Error::invalid("synth_stats", e.to_string()))?;
        }
    }
    fathom::data::io::write_rgb_png(&sheet, &grid)?;
    println!("\ncontact sheet: {sheet}");
    Ok(())
}
