//! Every shipped configuration (`configs/*.toml`) loads, names a model of the zoo and an
//! augmentation the data layer knows.

use fathom::experiment::{ExperimentConfig, MODELS};

#[test]
fn every_shipped_config_loads() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "toml") {
            continue;
        }
        let cfg = ExperimentConfig::load(Some(&path), &[])
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(
            MODELS.iter().any(|(name, _)| *name == cfg.model.name),
            "{}: unknown model {:?}",
            path.display(),
            cfg.model.name
        );
        fathom::experiment::data::train_pipeline(&cfg.data)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        n += 1;
    }
    assert!(n >= 7, "only {n} configs found in {}", dir.display());
}
