//! Batching, per-epoch shuffling, parallel decoding and bounded prefetch.
//!
//! An [`Epoch`] runs one producer thread that decodes (and augments) each batch's samples in
//! parallel with rayon and sends finished batches through a bounded channel, so at most
//! `prefetch` batches wait in memory while the training step runs. Everything random is a
//! function of `(seed, epoch, sample index)`: the order of an epoch, and the random number stream
//! each sample's transform gets. A run therefore sees the same batches whatever the thread count,
//! and a resumed run continues exactly (start an epoch at a batch with [`Loader::epoch_from`]).

use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use fathom_tensor::rng::splitmix64 as mix;
use fathom_tensor::{Error, Result, Rng};
use rayon::prelude::*;

use crate::batch::Batch;
use crate::dataset::Dataset;
use crate::sample::Sample;

/// A per-sample transform (augmentation pipeline), called with that sample's own random stream.
pub type SampleTransform = Arc<dyn Fn(Sample, &mut Rng) -> Result<Sample> + Send + Sync>;

/// How a [`Loader`] batches.
#[derive(Clone, Debug)]
pub struct LoaderConfig {
    /// Samples per batch.
    pub batch_size: usize,
    /// Shuffle the order every epoch (from `seed` and the epoch number).
    pub shuffle: bool,
    /// Seed of the order and of the transforms' random streams.
    pub seed: u64,
    /// Drop the last batch if it is smaller than `batch_size`.
    pub drop_last: bool,
    /// Batches decoded ahead of the consumer (≥ 1).
    pub prefetch: usize,
    /// Skip samples that fail to decode (counted and listed in [`Epoch::skipped`]) instead of
    /// ending the epoch with the error.
    pub skip_bad: bool,
}

impl LoaderConfig {
    /// Training defaults: shuffled, last partial batch dropped, 2 batches prefetched, seed 0.
    pub fn train(batch_size: usize) -> Self {
        LoaderConfig {
            batch_size,
            shuffle: true,
            seed: 0,
            drop_last: true,
            prefetch: 2,
            skip_bad: false,
        }
    }

    /// Evaluation defaults: in order, last partial batch kept.
    pub fn eval(batch_size: usize) -> Self {
        LoaderConfig {
            shuffle: false,
            drop_last: false,
            ..LoaderConfig::train(batch_size)
        }
    }
}

/// A sample that failed to decode or transform.
#[derive(Clone, Debug)]
pub struct SkippedSample {
    /// Dataset index.
    pub index: usize,
    /// The dataset's description of it (e.g. its path).
    pub name: String,
    /// The error message.
    pub error: String,
}

/// A sample whose ground-truth depth had non-finite pixels, which were made invalid
/// ([`Sample::invalidate_non_finite`]).
#[derive(Clone, Debug)]
pub struct NonFiniteDepth {
    /// Dataset index.
    pub index: usize,
    /// The dataset's description of it (e.g. its path).
    pub name: String,
    /// Non-finite depth pixels.
    pub pixels: usize,
}

/// Reads sample `i` and makes its non-finite ground truth invalid, recording the file in `log`.
fn read_sample(
    dataset: &dyn Dataset,
    i: usize,
    log: &Mutex<Vec<NonFiniteDepth>>,
) -> Result<Sample> {
    let mut s = dataset.get(i)?;
    let pixels = s.invalidate_non_finite();
    if pixels > 0 {
        log.lock().unwrap().push(NonFiniteDepth {
            index: i,
            name: dataset.describe(i),
            pixels,
        });
    }
    Ok(s)
}

/// Batches a dataset.
pub struct Loader {
    dataset: Arc<dyn Dataset>,
    transform: Option<SampleTransform>,
    config: LoaderConfig,
}

/// The random stream sample `index` gets in `epoch`.
pub fn sample_rng(seed: u64, epoch: u64, index: usize) -> Rng {
    Rng::seed(mix(mix(mix(seed) ^ epoch) ^ index as u64))
}

impl Loader {
    /// A loader over `dataset`. A batch size of 0 or a prefetch of 0 is an error.
    pub fn new(dataset: Arc<dyn Dataset>, config: LoaderConfig) -> Result<Self> {
        if config.batch_size == 0 || config.prefetch == 0 {
            return Err(Error::invalid(
                "Loader::new",
                format!(
                    "batch_size ({}) and prefetch ({}) must be at least 1",
                    config.batch_size, config.prefetch
                ),
            ));
        }
        if dataset.is_empty() {
            return Err(Error::invalid("Loader::new", "the dataset has no samples"));
        }
        Ok(Loader {
            dataset,
            transform: None,
            config,
        })
    }

    /// Applies `transform` to every sample after decoding.
    pub fn with_transform(mut self, transform: SampleTransform) -> Self {
        self.transform = Some(transform);
        self
    }

    /// Applies an augmentation pipeline (any [`Transform`](crate::augment::Transform)) to every
    /// sample after decoding.
    pub fn with_augment(self, t: impl crate::augment::Transform + 'static) -> Self {
        let t = Arc::new(t);
        self.with_transform(Arc::new(move |s, rng: &mut Rng| t.apply(s, rng)))
    }

    /// The configuration.
    pub fn config(&self) -> &LoaderConfig {
        &self.config
    }

    /// The dataset.
    pub fn dataset(&self) -> &Arc<dyn Dataset> {
        &self.dataset
    }

    /// Batches in one epoch.
    pub fn batches_per_epoch(&self) -> usize {
        let (n, b) = (self.dataset.len(), self.config.batch_size);
        if self.config.drop_last {
            n / b
        } else {
            n.div_ceil(b)
        }
    }

    /// The sample order of `epoch`: a seeded Fisher–Yates shuffle, or `0..len` unshuffled.
    pub fn order(&self, epoch: u64) -> Vec<usize> {
        let n = self.dataset.len();
        let mut order: Vec<usize> = (0..n).collect();
        if self.config.shuffle {
            let mut rng = Rng::seed(mix(
                mix(self.config.seed) ^ epoch.wrapping_mul(0xA24B_AED4_963E_E407)
            ));
            for i in (1..n).rev() {
                order.swap(i, rng.below(i as u64 + 1) as usize);
            }
        }
        order
    }

    /// Decodes and transforms one sample exactly as an epoch would.
    pub fn load(&self, epoch: u64, index: usize) -> Result<Sample> {
        let sample = read_sample(self.dataset.as_ref(), index, &Mutex::new(Vec::new()))?;
        match &self.transform {
            Some(t) => t(sample, &mut sample_rng(self.config.seed, epoch, index)),
            None => Ok(sample),
        }
    }

    /// Iterates over the batches of `epoch`.
    pub fn epoch(&self, epoch: u64) -> Epoch {
        self.epoch_from(epoch, 0)
    }

    /// Iterates over the batches of `epoch`, starting at batch `start` (for resuming mid-epoch).
    pub fn epoch_from(&self, epoch: u64, start: usize) -> Epoch {
        let order = self.order(epoch);
        let b = self.config.batch_size;
        let n_batches = self.batches_per_epoch();
        let chunks: Vec<Vec<usize>> = (start..n_batches)
            .map(|k| order[k * b..((k + 1) * b).min(order.len())].to_vec())
            .collect();
        let (tx, rx) = sync_channel::<Result<Batch>>(self.config.prefetch);
        let skipped = Arc::new(Mutex::new(Vec::new()));
        let non_finite = Arc::new(Mutex::new(Vec::new()));
        let worker = {
            let dataset = Arc::clone(&self.dataset);
            let transform = self.transform.clone();
            let (seed, skip_bad) = (self.config.seed, self.config.skip_bad);
            let skipped = Arc::clone(&skipped);
            let non_finite = Arc::clone(&non_finite);
            std::thread::spawn(move || {
                for chunk in chunks {
                    let results: Vec<(usize, Result<Sample>)> = chunk
                        .par_iter()
                        .map(|&i| {
                            let r = read_sample(dataset.as_ref(), i, &non_finite).and_then(|s| {
                                match &transform {
                                    Some(t) => t(s, &mut sample_rng(seed, epoch, i)),
                                    None => Ok(s),
                                }
                            });
                            (i, r)
                        })
                        .collect();
                    let mut good = Vec::with_capacity(results.len());
                    let mut failure = None;
                    for (i, r) in results {
                        match r {
                            Ok(s) => good.push((i, s)),
                            Err(e) if skip_bad => skipped.lock().unwrap().push(SkippedSample {
                                index: i,
                                name: dataset.describe(i),
                                error: e.to_string(),
                            }),
                            Err(e) => {
                                failure = Some(Error::invalid(
                                    "Loader",
                                    format!("sample {i} ({}): {e}", dataset.describe(i)),
                                ));
                                break;
                            }
                        }
                    }
                    let msg = match failure {
                        Some(e) => Err(e),
                        None if good.is_empty() => continue,
                        None => Batch::stack(good),
                    };
                    let stop = msg.is_err();
                    if tx.send(msg).is_err() || stop {
                        return;
                    }
                }
            })
        };
        Epoch {
            rx: Some(rx),
            worker: Some(worker),
            skipped,
            non_finite,
            failed: false,
        }
    }
}

/// The batches of one epoch, produced in the background.
pub struct Epoch {
    rx: Option<Receiver<Result<Batch>>>,
    worker: Option<JoinHandle<()>>,
    skipped: Arc<Mutex<Vec<SkippedSample>>>,
    non_finite: Arc<Mutex<Vec<NonFiniteDepth>>>,
    failed: bool,
}

impl Epoch {
    /// Samples skipped so far (with `skip_bad`).
    pub fn skipped(&self) -> Vec<SkippedSample> {
        self.skipped.lock().map(|s| s.clone()).unwrap_or_default()
    }
    /// Samples read so far whose ground truth had non-finite depth (made invalid pixels).
    pub fn non_finite_depth(&self) -> Vec<NonFiniteDepth> {
        self.non_finite
            .lock()
            .map(|s| s.clone())
            .unwrap_or_default()
    }
}

impl Iterator for Epoch {
    type Item = Result<Batch>;

    fn next(&mut self) -> Option<Result<Batch>> {
        if self.failed {
            return None;
        }
        let item = self.rx.as_ref()?.recv().ok()?;
        self.failed = item.is_err();
        Some(item)
    }
}

impl Drop for Epoch {
    fn drop(&mut self) {
        // Closing the channel makes the producer stop after its current batch.
        drop(self.rx.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// Result of [`scan`]: how many samples decoded and which did not.
#[derive(Clone, Debug, Default)]
pub struct ScanReport {
    /// Samples that decoded.
    pub ok: usize,
    /// Samples that failed, in index order.
    pub bad: Vec<SkippedSample>,
}

/// Decodes every sample of `dataset` in parallel to find bad files, calling `progress(done,
/// total)` as samples finish (from worker threads; keep it cheap).
pub fn scan(dataset: &dyn Dataset, progress: &(dyn Fn(usize, usize) + Sync)) -> ScanReport {
    let n = dataset.len();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let results: Vec<Option<SkippedSample>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let r = dataset.get(i).and_then(|s| s.validate());
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(k, n);
            r.err().map(|e| SkippedSample {
                index: i,
                name: dataset.describe(i),
                error: e.to_string(),
            })
        })
        .collect();
    let bad: Vec<SkippedSample> = results.into_iter().flatten().collect();
    ScanReport {
        ok: n - bad.len(),
        bad,
    }
}
