//! The dataset trait every loader and the in-memory synthetic generator implement.

use fathom_tensor::Result;

use crate::sample::Sample;

/// Which part of a dataset: each dataset defines its splits as its paper or repository does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Split {
    /// Training split.
    Train,
    /// Validation split.
    Val,
    /// Test split (for datasets with no separate test split, the same as validation).
    Test,
}

impl Split {
    /// Parses `train`, `val` / `validation`, `test`.
    pub fn parse(s: &str) -> Option<Split> {
        match s {
            "train" => Some(Split::Train),
            "val" | "validation" => Some(Split::Val),
            "test" => Some(Split::Test),
            _ => None,
        }
    }
}

/// Indexed access to samples. `get` decodes one sample from disk (or renders it) and may be called
/// from several threads at once; a bad file gives an error naming it.
pub trait Dataset: Send + Sync {
    /// Number of samples.
    fn len(&self) -> usize;

    /// True when the dataset has no samples.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Decodes sample `index` (`0..len()`).
    fn get(&self, index: usize) -> Result<Sample>;

    /// A short human-readable identifier of sample `index` (e.g. its relative path), for error
    /// reports and skipped-sample lists.
    fn describe(&self, index: usize) -> String;

    /// What opening the dataset dropped or ignored, one line each naming the file and the reason
    /// (only under a `skip_bad` option; without it these are errors). Empty by default.
    fn notes(&self) -> Vec<String> {
        Vec::new()
    }
}
