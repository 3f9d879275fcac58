//! Synthetic scenes written in each real layout come back through the real loaders unchanged
//! (up to each format's quantisation).

use fathom_data::export::{open_layout, write_synthetic, SynthSpec};
use fathom_data::synth::{render, SceneKind};
use fathom_data::tensor::Tensor;
use fathom_data::Split;

fn max_diff(a: &Tensor<f32>, b: &Tensor<f32>) -> f32 {
    assert_eq!(a.shape(), b.shape());
    a.data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn every_kind_round_trips_through_its_loader() {
    // (kind, index of the first training sample as written, depth tolerance from the format)
    let cases = [
        (SceneKind::Indoor, 0u64, 10.0 / 255.0 / 2.0 + 1e-4),
        (SceneKind::Underwater, 0, 1e-6),
        (SceneKind::Transparent, 0, 0.5e-3 + 1e-6),
        (SceneKind::Driving, 5, 0.5 / 256.0 + 1e-6),
    ];
    for (kind, first, tol) in cases {
        let dir = std::env::temp_dir().join(format!(
            "fathom-export-{}-{}",
            std::process::id(),
            kind.name()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = SynthSpec {
            kind,
            train: 3,
            val: 2,
            seed: 11,
            height: 24,
            width: 32,
        };
        write_synthetic(&dir, &spec, &|_, _| {}).unwrap();
        let train = open_layout(kind, &dir, Split::Train, 0).unwrap();
        let val = open_layout(kind, &dir, Split::Val, 0).unwrap();
        assert_eq!((train.len(), val.len()), (3, 2), "{}", kind.name());
        let got = train.get(0).unwrap();
        let want = render(kind, 11, first, 24, 32);
        assert!(
            max_diff(&got.rgb, &want.rgb) <= 0.5 / 255.0 + 1e-6,
            "{} rgb",
            kind.name()
        );
        assert_eq!(got.mask.data(), want.mask.data(), "{} mask", kind.name());
        assert!(
            max_diff(&got.depth, &want.depth) <= tol,
            "{} depth {}",
            kind.name(),
            max_diff(&got.depth, &want.depth)
        );
        if let Some(s) = &want.sparse {
            let g = got
                .sparse
                .as_ref()
                .unwrap_or_else(|| panic!("{} lost its sparse depth", kind.name()));
            let n_want = s.data().iter().filter(|&&d| d > 0.0).count();
            let n_got = g.data().iter().filter(|&&d| d > 0.0).count();
            assert_eq!(n_got, n_want, "{} sparse points", kind.name());
        }
        if kind == SceneKind::Transparent {
            assert_eq!(
                got.object_mask.unwrap().data(),
                want.object_mask.unwrap().data()
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
    // Aerial: the loader's own 70/20/10 split of all 5 samples.
    let dir = std::env::temp_dir().join(format!("fathom-export-{}-aerial", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let spec = SynthSpec {
        kind: SceneKind::Aerial,
        train: 7,
        val: 3,
        seed: 2,
        height: 16,
        width: 16,
    };
    write_synthetic(&dir, &spec, &|_, _| {}).unwrap();
    let n: Vec<usize> = [Split::Train, Split::Val, Split::Test]
        .iter()
        .map(|&s| open_layout(SceneKind::Aerial, &dir, s, 0).unwrap().len())
        .collect();
    assert_eq!(n, vec![7, 2, 1]);
    let _ = std::fs::remove_dir_all(&dir);
}
