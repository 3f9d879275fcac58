//! Renders a few samples of every synthetic kind and writes RGB | depth | sparse tiles to a folder.
//!
//! `cargo run --release -p fathom-data --example synth_preview -- OUT_DIR [N] [H] [W]`

use fathom_data::synth::{render, SceneKind};
use fathom_data::viz::{colorize_depth, tile_grid, ColorMap};

fn main() -> fathom_data::tensor::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "synth_preview".into());
    let n: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(4);
    let h: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(240);
    let w: usize = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(320);
    std::fs::create_dir_all(&out)
        .map_err(|e| fathom_data::tensor::Error::invalid("preview", e.to_string()))?;
    for kind in SceneKind::ALL {
        let mut tiles = Vec::new();
        for i in 0..n {
            let s = render(kind, 7, i, h, w);
            tiles.push(s.rgb.clone());
            tiles.push(colorize_depth(
                &s.depth,
                Some(&s.mask),
                Some((0.0, kind.max_depth())),
                ColorMap::Turbo,
            )?);
            let extra = s
                .sparse
                .as_ref()
                .or(s.raw_depth.as_ref())
                .unwrap_or(&s.depth);
            tiles.push(colorize_depth(
                extra,
                None,
                Some((0.0, kind.max_depth())),
                ColorMap::Turbo,
            )?);
        }
        let grid = tile_grid(&tiles, 3, 2, 1.0)?;
        fathom_data::io::write_rgb_png(format!("{out}/{}.png", kind.name()), &grid)?;
    }
    Ok(())
}
