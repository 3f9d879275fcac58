//! Parameter counts of the KD paper's models against docs/models/guidedepth.md, docs/models/uwdepth.md and the original
//! state_dict key layouts.

use fathom_models::guidedepth::GuideDepth;
use fathom_models::uwdepth::UwDepth;
use fathom_nn::{named_parameters, parameter_count, Entry, Module};
use fathom_tensor::Rng;

/// State keys in visiting order, as `state_dict()` lists them (dropout generators left out).
pub(crate) fn keys(m: &dyn Module) -> Vec<String> {
    let mut out = vec![];
    m.visit("", &mut |n, e| {
        if !matches!(e, Entry::Rng(_)) {
            out.push(n.to_string());
        }
    });
    out
}

pub(crate) fn count_prefix(m: &dyn Module, prefix: &str) -> usize {
    named_parameters(m)
        .iter()
        .filter(|(n, _)| n.starts_with(prefix))
        .map(|(_, p)| p.numel())
        .sum()
}

#[test]
fn guidedepth_counts_and_keys() {
    let mut rng = Rng::seed(0);
    let m = GuideDepth::new(&mut rng);
    assert_eq!(parameter_count(&m), 5_824_513);
    assert_eq!(count_prefix(&m, "feature_extractor."), 5_698_912);
    assert_eq!(count_prefix(&m, "up_1."), 94_880);
    assert_eq!(count_prefix(&m, "up_2."), 24_400);
    assert_eq!(count_prefix(&m, "up_3."), 6_321);
    let table = fathom_models::kd_blocks::parameter_table(&m, 1);
    assert!(
        table.contains("up_2") && table.contains("5824513"),
        "{table}"
    );
    let k = keys(&m);
    assert_eq!(k.len(), 471, "state_dict entries");
    let bn = k
        .iter()
        .filter(|n| n.ends_with("num_batches_tracked"))
        .count();
    assert_eq!(bn, 73, "BatchNorm modules");
    assert_eq!(k[0], "feature_extractor.conv1.0.weight");
    assert_eq!(k[k.len() - 1], "up_3.SE_block.fc.2.weight");
    for must in [
        "feature_extractor.conv1.0.bias",
        "feature_extractor.conv1.4.running_var",
        "feature_extractor.layer3_.1.bn2.weight",
        "feature_extractor.layer4.0.downsample.1.running_mean",
        "feature_extractor.layer5_.0.downsample.0.weight",
        "feature_extractor.layer5.0.conv3.weight",
        "feature_extractor.down4.4.bias",
        "feature_extractor.spp.scale4.3.weight",
        "feature_extractor.spp.scale1.1.weight",
        "feature_extractor.spp.scale0.2.weight",
        "feature_extractor.spp.process3.0.bias",
        "feature_extractor.spp.compression.2.weight",
        "feature_extractor.spp.shortcut.0.running_var",
        "feature_extractor.final_layer.conv2.bias",
        "up_1.feature_conv.3.bias",
        "up_2.guide_conv.4.running_mean",
        "up_3.comb_conv.0.weight",
        "up_1.reduce.bias",
        "up_1.SE_block.fc.0.weight",
    ] {
        assert!(k.iter().any(|n| n == must), "missing {must}");
    }
    assert!(!k
        .iter()
        .any(|n| n.contains("SE_block") && n.ends_with("bias")));
    assert!(!k
        .iter()
        .any(|n| n.contains("spp.") && n.ends_with(".2.bias")));
}

#[test]
fn guidedepth_s_count() {
    let mut rng = Rng::seed(0);
    assert_eq!(parameter_count(&GuideDepth::small(&mut rng)), 5_723_273);
}

#[test]
fn uwdepth_counts_and_keys() {
    let mut rng = Rng::seed(0);
    let m = UwDepth::new(&mut rng);
    assert_eq!(parameter_count(&m), 15_594_325);
    // The encoder count includes the classifier (torchvision MobileNetV2: 3,504,872).
    assert_eq!(count_prefix(&m, "encoder."), 3_504_872);
    assert_eq!(
        count_prefix(&m, "encoder.original_model.classifier."),
        1_281_000
    );
    assert_eq!(count_prefix(&m, "decoder."), 10_936_604);
    assert_eq!(count_prefix(&m, "mViT."), 1_148_929);
    assert_eq!(count_prefix(&m, "conv_out."), 3_920);
    let k = keys(&m);
    assert_eq!(k[0], "encoder.original_model.features.0.0.weight");
    assert_eq!(k[k.len() - 1], "conv_out.0.bias");
    for must in [
        "encoder.original_model.features.0.1.num_batches_tracked",
        "encoder.original_model.features.1.conv.0.0.weight",
        "encoder.original_model.features.1.conv.0.1.running_var",
        "encoder.original_model.features.1.conv.1.weight",
        "encoder.original_model.features.1.conv.2.bias",
        "encoder.original_model.features.5.conv.1.0.weight",
        "encoder.original_model.features.17.conv.3.running_mean",
        "encoder.original_model.features.18.1.weight",
        "encoder.original_model.classifier.1.weight",
        "decoder.conv1x1.bias",
        "decoder.up5.convB.weight",
        "mViT.patch_transformer_encoder.positional_encodings",
        "mViT.patch_transformer_encoder.embedding_convPxP.weight",
        "mViT.patch_transformer_encoder.transformer_encoder.layers.3.self_attn.in_proj_weight",
        "mViT.patch_transformer_encoder.transformer_encoder.layers.0.self_attn.out_proj.bias",
        "mViT.patch_transformer_encoder.transformer_encoder.layers.2.norm2.weight",
        "mViT.mlp.4.bias",
    ] {
        assert!(k.iter().any(|n| n == must), "missing {must}");
    }
    // 52 BN modules in torchvision's MobileNetV2 (stem, 17 blocks, last conv).
    let bn = k
        .iter()
        .filter(|n| n.ends_with("num_batches_tracked"))
        .count();
    assert_eq!(bn, 52);
}

#[test]
fn kd_student_counts() {
    use fathom_models::kd_blocks::parameter_table;
    use fathom_models::kd_student::{KdInputs, KdStudent, KdVariant};
    let mut rng = Rng::seed(0);
    let mut counts = vec![];
    for v in [
        KdVariant::Baseline,
        KdVariant::Kd,
        KdVariant::KdGtm,
        KdVariant::KdGtmGlfm,
    ] {
        let m = KdStudent::new(v, &mut rng);
        let n = parameter_count(&m);
        println!("{v:?}: {n}\n{}", parameter_table(&m, 1));
        counts.push(n);
        assert_eq!(count_prefix(&m, "guidedepth."), 5_824_513);
    }
    // The paper reports 5.83 / 5.83 / 6.03 / 6.16 M; with our D^S = 32 and layer choices
    // [ours] GTM adds 53,329 and GLFM 30,226 parameters.
    assert_eq!(counts, vec![5_824_513, 5_826_097, 5_877_842, 5_908_068]);
    // The paper's inputs: GTM's downsample is a Conv4×4 s4 on 3 channels (1,536 weights instead
    // of the 3×3 s2 conv's 4,608 on 16), GLFM's on 2 (1,024 instead of 1,440 on 5).
    let paper: Vec<usize> = [KdVariant::KdGtm, KdVariant::KdGtmGlfm]
        .into_iter()
        .map(|v| parameter_count(&KdStudent::with_inputs(v, KdInputs::Paper, &mut rng)))
        .collect();
    assert_eq!(paper, vec![5_874_770, 5_904_580]);
}
