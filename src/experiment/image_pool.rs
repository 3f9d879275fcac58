//! CycleGAN's history of generated images (`util/image_pool.py`, Shrivastava et al.): the
//! discriminator sees a mix of the newest fakes and older ones, which steadies its training.

use fathom_tensor::{Error, Result, Rng, Tensor};

/// Up to `size` earlier generated images and the generator that picks from them.
pub struct ImagePool {
    size: usize,
    images: Vec<Tensor<f32>>,
    rng: Rng,
}

impl ImagePool {
    /// An empty pool of `size` images (CycleGAN: 50; 0 passes every image through).
    pub fn new(size: usize, seed: u64) -> Self {
        ImagePool {
            size,
            images: vec![],
            rng: Rng::seed(seed),
        }
    }

    /// The original's `query` on a batch `N×C×H×W`, image by image: while the pool fills, an
    /// image is stored and returned; after, with probability ½ a random stored image is
    /// returned and replaced by it, else it is returned itself.
    pub fn query(&mut self, batch: &Tensor<f32>) -> Result<Tensor<f32>> {
        if self.size == 0 {
            return Ok(batch.clone());
        }
        let mut out = Vec::with_capacity(batch.shape()[0]);
        for i in 0..batch.shape()[0] {
            let image = batch.narrow(0, i, 1)?;
            if self.images.len() < self.size {
                self.images.push(image.clone());
                out.push(image);
            } else if self.rng.next_f64() > 0.5 {
                let id = self.rng.below(self.size as u64) as usize;
                out.push(std::mem::replace(&mut self.images[id], image));
            } else {
                out.push(image);
            }
        }
        Tensor::concat(&out.iter().collect::<Vec<_>>(), 0)
    }

    /// The pool for a checkpoint: `<prefix>rng` (the generator's 48 bytes as values) and
    /// `<prefix><i>` for each stored image.
    pub fn state(&self, prefix: &str) -> Vec<(String, Tensor<f32>)> {
        let rng: Vec<f32> = self.rng.state().iter().map(|&b| b as f32).collect();
        let mut s = vec![(
            format!("{prefix}rng"),
            Tensor::from_vec(rng, &[48]).expect("48 values"),
        )];
        s.extend(
            self.images
                .iter()
                .enumerate()
                .map(|(i, t)| (format!("{prefix}{i}"), t.clone())),
        );
        s
    }

    /// Restores [`ImagePool::state`] from the entries under `prefix` (none: the pool stays
    /// empty and freshly seeded).
    pub fn load_state(&mut self, prefix: &str, state: &[(String, Tensor<f32>)]) -> Result<()> {
        let mine: Vec<(&str, &Tensor<f32>)> = state
            .iter()
            .filter_map(|(k, t)| k.strip_prefix(prefix).map(|k| (k, t)))
            .collect();
        if mine.is_empty() {
            return Ok(());
        }
        let bad = |m: String| Error::invalid("resume", format!("image pool {prefix}: {m}"));
        let rng = mine
            .iter()
            .find(|(k, _)| *k == "rng")
            .ok_or_else(|| bad("no rng entry".into()))?
            .1;
        let bytes: Vec<u8> = rng.data().iter().map(|&v| v as u8).collect();
        let bytes: [u8; 48] = bytes
            .try_into()
            .map_err(|_| bad(format!("rng has {} values, expected 48", rng.numel())))?;
        let n = mine.len() - 1;
        let mut images = Vec::with_capacity(n);
        for i in 0..n {
            let t = mine
                .iter()
                .find(|(k, _)| *k == i.to_string())
                .ok_or_else(|| bad(format!("image {i} of {n} missing")))?;
            images.push(t.1.clone());
        }
        self.rng = Rng::from_state(&bytes);
        self.images = images;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(v: &[f32]) -> Tensor<f32> {
        Tensor::from_vec(v.to_vec(), &[v.len(), 1, 1, 1]).unwrap()
    }

    #[test]
    fn the_pool_fills_then_swaps_about_half_and_restores_exactly() {
        let mut pool = ImagePool::new(3, 7);
        // Filling: everything passes through and is kept.
        assert_eq!(pool.query(&batch(&[1.0, 2.0])).unwrap().data(), [1.0, 2.0]);
        assert_eq!(pool.query(&batch(&[3.0, 4.0])).unwrap().data(), [3.0, 4.0]);
        // Full: each image comes back itself or swapped for a stored one.
        let snapshot = pool.state("p.");
        let mut swapped = 0;
        let mut seen = vec![];
        for k in 0..200 {
            let x = 10.0 + k as f32;
            let y = pool.query(&batch(&[x])).unwrap().data()[0];
            if y != x {
                swapped += 1;
                assert!(y < x, "a swap returns an earlier image");
            }
            seen.push(y);
        }
        assert!((70..130).contains(&swapped), "{swapped} of 200 swapped");
        // A restored pool continues identically.
        let mut again = ImagePool::new(3, 99);
        again.load_state("p.", &snapshot).unwrap();
        let replay: Vec<f32> = (0..200)
            .map(|k| again.query(&batch(&[10.0 + k as f32])).unwrap().data()[0])
            .collect();
        assert_eq!(replay, seen);
        let e = again
            .load_state("p.", &snapshot[1..])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no rng entry"), "{e}");
        // Size 0 passes everything through.
        let mut off = ImagePool::new(0, 1);
        assert_eq!(off.query(&batch(&[5.0])).unwrap().data(), [5.0]);
    }
}
