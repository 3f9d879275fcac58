//! The results table of TransCG and seed 004: RMSE, REL, MAE and the δ1.05 / 1.10 / 1.25
//! accuracies (×100), on every scored pixel and on the transparent objects (`masked_*`), one
//! row per run — the layout of TransCG's and SRNet-Trans's tables.

/// The columns: (metric name in fathom, heading, factor).
pub const COLUMNS: &[(&str, &str, f64)] = &[
    ("rmse", "RMSE", 1.0),
    ("abs_rel", "REL", 1.0),
    ("mae", "MAE", 1.0),
    ("delta_1.05", "δ1.05", 100.0),
    ("delta_1.10", "δ1.10", 100.0),
    ("delta1", "δ1.25", 100.0),
];

/// A markdown table of `rows` (a label and a run's metrics, as `RunSummary::metrics`): for each
/// run one line on all scored pixels and one on the objects; a missing metric prints as `–`. A
/// row without any object metric (`masked_*`), such as a published one whose pixel set its
/// source does not state, gets one line with `–` as its pixels.
pub fn transcg_table(rows: &[(String, Vec<(String, f64)>)]) -> String {
    let heading: Vec<&str> = COLUMNS.iter().map(|c| c.1).collect();
    let mut out = format!(
        "| model | pixels | {} |\n|---|---|{}\n",
        heading.join(" | "),
        "---:|".repeat(COLUMNS.len())
    );
    for (label, metrics) in rows {
        let has_objects = metrics.iter().any(|(k, _)| k.starts_with("masked_"));
        let regions: &[(&str, &str)] = if has_objects {
            &[("all", ""), ("objects", "masked_")]
        } else {
            &[("–", "")]
        };
        for &(region, prefix) in regions {
            let cells: Vec<String> = COLUMNS
                .iter()
                .map(|(name, _, factor)| {
                    let key = format!("{prefix}{name}");
                    match metrics.iter().find(|(k, _)| *k == key) {
                        Some((_, v)) if v.is_finite() => format!("{:.4}", v * factor),
                        _ => "–".to_string(),
                    }
                })
                .collect();
            out.push_str(&format!("| {label} | {region} | {} |\n", cells.join(" | ")));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_scale_the_accuracies_and_mark_what_is_missing() {
        let m = vec![
            ("rmse".to_string(), 0.5),
            ("delta1".to_string(), 0.25),
            ("masked_rmse".to_string(), 0.125),
        ];
        let t = transcg_table(&[("net".to_string(), m)]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[2], "| net | all | 0.5000 | – | – | – | – | 25.0000 |");
        assert_eq!(lines[3], "| net | objects | 0.1250 | – | – | – | – | – |");
        let published = vec![("rmse".to_string(), 0.018)];
        let t = transcg_table(&[("paper".to_string(), published)]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[2], "| paper | – | 0.0180 | – | – | – | – | – |");
    }
}
