//! Round trips and error cases of `fathom_data::io` on small files written into a temp folder.

use std::path::{Path, PathBuf};

use fathom_data::io::*;
use fathom_data::tensor::Tensor;

/// A fresh, empty folder for one test, removed when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("fathom-io-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
    fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const SIZES: [(usize, usize); 4] = [(1, 1), (3, 5), (7, 2), (16, 9)];

/// Deterministic pseudo-random values in [0, 1).
fn values(n: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        })
        .collect()
}

/// A 3×H×W image whose values are exact multiples of 1/255.
fn rgb8_image(h: usize, w: usize, seed: u64) -> Tensor<f32> {
    let v = values(3 * h * w, seed)
        .into_iter()
        .map(|x| (x * 256.0).floor().min(255.0) / 255.0)
        .collect();
    Tensor::from_vec(v, &[3, h, w]).unwrap()
}

/// A 1×H×W depth map in (0.5, 80.5) metres × `gain` with every third pixel invalid (0, NaN, or
/// negative) and, for larger images, one infinite pixel.
fn depth_map(h: usize, w: usize, seed: u64, gain: f32) -> Tensor<f32> {
    let mut v: Vec<f32> = values(h * w, seed)
        .into_iter()
        .map(|x| (0.5 + 80.0 * x) * gain)
        .collect();
    for (i, d) in v.iter_mut().enumerate() {
        match i % 9 {
            2 => *d = 0.0,
            5 => *d = f32::NAN,
            8 => *d = -1.5,
            _ => {}
        }
    }
    if v.len() > 10 {
        v[10] = f32::INFINITY;
    }
    Tensor::from_vec(v, &[1, h, w]).unwrap()
}

fn is_valid(d: f32) -> bool {
    d.is_finite() && d > 0.0
}

/// Checks that `err`'s message names `path` and contains `what`.
fn assert_err_names(err: impl std::fmt::Display, path: &Path, what: &str) {
    let msg = err.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "message {msg:?} does not name {}",
        path.display()
    );
    assert!(
        msg.to_lowercase().contains(&what.to_lowercase()),
        "message {msg:?} does not say {what:?}"
    );
}

/// Checks the folder holds exactly `expected` entries (no temporary file left behind).
fn assert_only_files(dir: &TempDir, expected: usize) {
    let n = std::fs::read_dir(&dir.0).unwrap().count();
    assert_eq!(n, expected, "stray files in {}", dir.0.display());
}

#[test]
fn rgb_png_round_trip_is_exact() {
    let dir = TempDir::new("rgb_png");
    for (k, &(h, w)) in SIZES.iter().enumerate() {
        let img = rgb8_image(h, w, k as u64);
        let p = dir.path(&format!("img{k}.png"));
        write_rgb_png(&p, &img).unwrap();
        let back = read_rgb_png(&p).unwrap();
        assert_eq!(back.shape(), &[3, h, w]);
        assert_eq!(back.data(), img.data(), "size {h}×{w}");
    }
    assert_only_files(&dir, SIZES.len());
}

#[test]
fn rgb_png_write_quantises_and_clamps() {
    let dir = TempDir::new("rgb_png_q");
    let img = Tensor::from_vec(vec![-0.5, 0.5, 2.0, f32::NAN, 0.1, 1.0], &[3, 1, 2]).unwrap();
    let p = dir.path("q.png");
    write_rgb_png(&p, &img).unwrap();
    let back = read_rgb_png(&p).unwrap();
    let want: Vec<f32> = [0u8, 128, 255, 0, 26, 255]
        .iter()
        .map(|&v| v as f32 / 255.0)
        .collect();
    assert_eq!(back.data(), &want[..]);
}

#[test]
fn gray_png_reads_as_rgb() {
    // A depth PNG is 16-bit gray: read as RGB it becomes three equal channels (high byte / 255).
    let dir = TempDir::new("gray_png");
    let p = dir.path("g.png");
    let depth = Tensor::from_vec(vec![256.0, 51200.0], &[1, 1, 2]).unwrap();
    write_depth_png(&p, &depth, 1.0).unwrap();
    let rgb = read_rgb_png(&p).unwrap();
    assert_eq!(rgb.shape(), &[3, 1, 2]);
    let want = [1.0 / 255.0, 200.0 / 255.0];
    for c in 0..3 {
        assert_eq!(&rgb.data()[2 * c..2 * c + 2], &want);
    }
}

#[test]
fn depth_png_round_trip_within_half_scale() {
    let dir = TempDir::new("depth_png");
    // gain keeps depths below 65535·scale so nothing clamps.
    for (scale, gain) in [(1.0f32 / 256.0, 1.0f32), (1.0 / 1000.0, 0.6)] {
        for (k, &(h, w)) in SIZES.iter().enumerate() {
            let depth = depth_map(h, w, k as u64, gain);
            let p = dir.path(&format!("d{k}.png"));
            write_depth_png(&p, &depth, scale).unwrap();
            let (back, mask) = read_depth_png(&p, scale).unwrap();
            assert_eq!(back.shape(), &[1, h, w]);
            assert_eq!(mask.shape(), &[1, h, w]);
            for ((&d, &b), &m) in depth.data().iter().zip(back.data()).zip(mask.data()) {
                if is_valid(d) {
                    assert_eq!(m, 1.0, "valid depth {d} lost");
                    assert!(
                        (b - d).abs() <= scale / 2.0 + 1e-6,
                        "{d} came back as {b} (scale {scale})"
                    );
                } else {
                    assert_eq!(m, 0.0, "invalid depth {d} came back valid");
                    assert_eq!(b, 0.0);
                }
            }
        }
    }
}

#[test]
fn depth_png_kitti_rule_small_and_large_depths() {
    let dir = TempDir::new("depth_png_rule");
    let p = dir.path("r.png");
    // Tiny positive depth → 1 (stays valid); huge depth clamps to 65535.
    let depth = Tensor::from_vec(vec![1e-6, 1e6, 1.0], &[3, 1]).unwrap();
    write_depth_png(&p, &depth, 1.0 / 256.0).unwrap();
    let (back, mask) = read_depth_png(&p, 1.0 / 256.0).unwrap();
    assert_eq!(back.shape(), &[1, 3, 1]);
    assert_eq!(mask.data(), &[1.0, 1.0, 1.0]);
    assert_eq!(back.data(), &[1.0 / 256.0, 65535.0 / 256.0, 1.0]);
}

#[test]
fn depth_tiff_round_trip_bit_exact() {
    let dir = TempDir::new("depth_tiff");
    for (k, &(h, w)) in SIZES.iter().enumerate() {
        let depth = depth_map(h, w, 100 + k as u64, 1.0);
        let p = dir.path(&format!("d{k}_SeaErra_abs_depth.tif"));
        write_depth_tiff(&p, &depth).unwrap();
        let (back, mask) = read_depth_tiff(&p).unwrap();
        assert_eq!(back.shape(), &[1, h, w]);
        assert_eq!(mask.shape(), &[1, h, w]);
        for ((&d, &b), &m) in depth.data().iter().zip(back.data()).zip(mask.data()) {
            if is_valid(d) {
                assert_eq!((m, b.to_bits()), (1.0, d.to_bits()));
            } else {
                assert_eq!((m, b), (0.0, 0.0), "invalid depth {d}");
            }
        }
    }
    assert_only_files(&dir, SIZES.len());
}

#[test]
fn depth_tiff_is_lzw_compressed() {
    let dir = TempDir::new("depth_tiff_lzw");
    let p = dir.path("flat.tif");
    // A constant map compresses far below its 4·64·64 raw bytes only if compression is on.
    write_depth_tiff(
        &p,
        &Tensor::from_vec(vec![2.5; 64 * 64], &[1, 64, 64]).unwrap(),
    )
    .unwrap();
    let len = std::fs::metadata(&p).unwrap().len();
    assert!(len < 4 * 64 * 64 / 4, "file is {len} bytes");
    let (back, _) = read_depth_tiff(&p).unwrap();
    assert!(back.data().iter().all(|&v| v == 2.5));
}

#[test]
fn rgb_tiff_round_trip_is_exact() {
    let dir = TempDir::new("rgb_tiff");
    for (k, &(h, w)) in SIZES.iter().enumerate() {
        let img = rgb8_image(h, w, 200 + k as u64);
        let p = dir.path(&format!("{k:017}.tiff"));
        write_rgb_tiff(&p, &img).unwrap();
        let back = read_rgb_tiff(&p).unwrap();
        assert_eq!(back.shape(), &[3, h, w]);
        assert_eq!(back.data(), img.data());
    }
}

#[test]
fn tiff_readers_reject_the_other_kind() {
    let dir = TempDir::new("tiff_kind");
    let rgb = dir.path("rgb.tiff");
    let depth = dir.path("depth.tif");
    write_rgb_tiff(&rgb, &rgb8_image(2, 3, 1)).unwrap();
    write_depth_tiff(&depth, &depth_map(2, 3, 1, 1.0)).unwrap();
    assert_err_names(
        read_depth_tiff(&rgb).unwrap_err(),
        &rgb,
        "float32 grayscale",
    );
    assert_err_names(read_rgb_tiff(&depth).unwrap_err(), &depth, "8-bit RGB");
}

#[test]
fn pfm_round_trip_bit_exact_both_endians() {
    let dir = TempDir::new("pfm");
    let bits = |t: &Tensor<f32>| t.data().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for endian in [Endian::Little, Endian::Big] {
        for c in [1, 3] {
            for (k, &(h, w)) in SIZES.iter().enumerate() {
                let mut v: Vec<f32> = values(c * h * w, k as u64)
                    .into_iter()
                    .map(|x| x * 100.0 - 7.0)
                    .collect();
                v[0] = f32::NAN;
                if v.len() > 2 {
                    v[1] = f32::INFINITY;
                    v[2] = -0.0;
                }
                let img = Tensor::from_vec(v, &[c, h, w]).unwrap();
                let p = dir.path(&format!("d{k}_{c}.pfm"));
                write_pfm(&p, &img, endian).unwrap();
                let (back, e) = read_pfm(&p).unwrap();
                assert_eq!(e, endian);
                assert_eq!(back.shape(), &[c, h, w]);
                assert_eq!(bits(&back), bits(&img), "{endian:?} c={c} {h}×{w}");
            }
        }
    }
}

#[test]
fn pfm_rows_are_stored_bottom_to_top() {
    let dir = TempDir::new("pfm_flip");
    let p = dir.path("hand.pfm");
    // Hand-written little-endian Pf, 2 wide × 2 high: file rows are [1, 2] (bottom) then [3, 4] (top).
    let mut bytes = b"Pf\n2 2\n-1.0\n".to_vec();
    for v in [1.0f32, 2.0, 3.0, 4.0] {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(&p, &bytes).unwrap();
    let (t, e) = read_pfm(&p).unwrap();
    assert_eq!(e, Endian::Little);
    assert_eq!(t.shape(), &[1, 2, 2]);
    assert_eq!(t.data(), &[3.0, 4.0, 1.0, 2.0]);
    // And the writer produces exactly these bytes.
    let q = dir.path("written.pfm");
    write_pfm(&q, &t, Endian::Little).unwrap();
    assert_eq!(std::fs::read(&q).unwrap(), bytes);

    // A hand-written big-endian PF colour pixel pair: channels interleaved per pixel.
    let c = dir.path("colour.pfm");
    let mut bytes = b"PF\n2 1\n1.0\n".to_vec();
    for v in [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0] {
        bytes.extend_from_slice(&v.to_be_bytes());
    }
    std::fs::write(&c, &bytes).unwrap();
    let (t, e) = read_pfm(&c).unwrap();
    assert_eq!(e, Endian::Big);
    assert_eq!(t.shape(), &[3, 1, 2]);
    assert_eq!(t.data(), &[1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
}

#[test]
fn csv_points_round_trip_and_header_optional() {
    let dir = TempDir::new("csv");
    let pts = vec![
        SparsePoint {
            row: 12.5,
            col: 300.25,
            depth: 3.75,
        },
        SparsePoint {
            row: 0.0,
            col: 0.0,
            depth: 0.1 + 0.2,
        },
        SparsePoint {
            row: 239.0,
            col: 319.0,
            depth: 0.0,
        },
    ];
    let p = dir.path("features.csv");
    write_points_csv(&p, &pts).unwrap();
    assert!(std::fs::read_to_string(&p)
        .unwrap()
        .starts_with("row,column,depth\n"));
    assert_eq!(read_points_csv(&p).unwrap(), pts);

    let q = dir.path("noheader.csv");
    std::fs::write(&q, "1,2,3\r\n 4.5 , 5.5 , 6.5\n\n").unwrap();
    assert_eq!(
        read_points_csv(&q).unwrap(),
        vec![
            SparsePoint {
                row: 1.0,
                col: 2.0,
                depth: 3.0
            },
            SparsePoint {
                row: 4.5,
                col: 5.5,
                depth: 6.5
            }
        ]
    );

    // Columns found by name: a pandas index column and a reordered header.
    let r = dir.path("indexed.csv");
    std::fs::write(&r, ",depth,column,row\n0,9.0,8.0,7.0\n").unwrap();
    assert_eq!(
        read_points_csv(&r).unwrap(),
        vec![SparsePoint {
            row: 7.0,
            col: 8.0,
            depth: 9.0
        }]
    );

    let empty = dir.path("empty.csv");
    std::fs::write(&empty, "row,column,depth\n").unwrap();
    assert!(read_points_csv(&empty).unwrap().is_empty());
}

#[test]
fn csv_bad_row_names_file_and_line() {
    let dir = TempDir::new("csv_bad");
    let p = dir.path("bad.csv");
    std::fs::write(&p, "row,column,depth\n1,2,3\n4,five,6\n").unwrap();
    let err = read_points_csv(&p).unwrap_err();
    assert_err_names(&err, &p, "line 3");
    assert_err_names(&err, &p, "five");
    let q = dir.path("short.csv");
    std::fs::write(&q, "1,2,3\n4,5\n").unwrap();
    assert_err_names(read_points_csv(&q).unwrap_err(), &q, "line 2");
    let h = dir.path("header.csv");
    std::fs::write(&h, "a,b,c\n1,2,3\n").unwrap();
    assert_err_names(read_points_csv(&h).unwrap_err(), &h, "line 1");
}

/// A version-1 `.npy` file of `descr` and `shape` holding `payload`.
fn npy_bytes(descr: &str, shape: &str, payload: &[u8]) -> Vec<u8> {
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(payload);
    out
}

#[test]
fn npy_intrinsics_f64_and_f32() {
    let dir = TempDir::new("npy");
    let k = [[910.5, 0.0, 640.25], [0.0, 911.0, 360.75], [0.0, 0.0, 1.0]];
    let flat: Vec<f64> = k.iter().flatten().copied().collect();
    let p = dir.path("1-camIntrinsics-D435.npy");
    let payload: Vec<u8> = flat.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&p, npy_bytes("<f8", "(3, 3)", &payload)).unwrap();
    assert_eq!(read_intrinsics_npy(&p).unwrap(), k);

    let q = dir.path("f32.npy");
    let payload: Vec<u8> = flat
        .iter()
        .flat_map(|&v| (v as f32).to_le_bytes())
        .collect();
    std::fs::write(&q, npy_bytes("<f4", "(3, 3)", &payload)).unwrap();
    assert_eq!(read_intrinsics_npy(&q).unwrap(), k);
    assert_eq!(read_npy(&q).unwrap().shape(), &[3, 3]);

    let v = dir.path("vector.npy");
    let payload: Vec<u8> = [1.5f64, 2.5].iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(&v, npy_bytes("<f8", "(2,)", &payload)).unwrap();
    let t = read_npy(&v).unwrap();
    assert_eq!((t.shape(), t.data()), (&[2][..], &[1.5, 2.5][..]));
}

#[test]
fn npy_errors_are_clear() {
    let dir = TempDir::new("npy_bad");
    let nine: Vec<u8> = (0..9).flat_map(|v| (v as f64).to_le_bytes()).collect();
    let four: Vec<u8> = (0..4).flat_map(|v| (v as f64).to_le_bytes()).collect();

    let wrong = dir.path("wrong_shape.npy");
    std::fs::write(&wrong, npy_bytes("<f8", "(2, 2)", &four)).unwrap();
    assert_err_names(read_intrinsics_npy(&wrong).unwrap_err(), &wrong, "3×3");

    let short = dir.path("truncated.npy");
    std::fs::write(&short, npy_bytes("<f8", "(3, 3)", &nine[..40])).unwrap();
    assert_err_names(
        read_intrinsics_npy(&short).unwrap_err(),
        &short,
        "expected 72",
    );

    let big_endian = dir.path("be.npy");
    std::fs::write(&big_endian, npy_bytes(">f8", "(3, 3)", &nine)).unwrap();
    assert_err_names(
        read_npy(&big_endian).unwrap_err(),
        &big_endian,
        "unsupported dtype",
    );

    let ints = dir.path("int.npy");
    std::fs::write(&ints, npy_bytes("<i8", "(3, 3)", &nine)).unwrap();
    assert_err_names(read_npy(&ints).unwrap_err(), &ints, "unsupported dtype");

    let fortran = dir.path("fortran.npy");
    let mut bytes = npy_bytes("<f8", "(3, 3)", &nine);
    let at = bytes.windows(5).position(|w| w == b"False").unwrap();
    bytes.splice(at..at + 5, b"True ".iter().copied());
    std::fs::write(&fortran, bytes).unwrap();
    assert_err_names(read_npy(&fortran).unwrap_err(), &fortran, "Fortran");

    let header_cut = dir.path("header_cut.npy");
    std::fs::write(&header_cut, &npy_bytes("<f8", "(3, 3)", &nine)[..30]).unwrap();
    assert_err_names(read_npy(&header_cut).unwrap_err(), &header_cut, "truncated");

    let text = dir.path("text.npy");
    std::fs::write(&text, "not numpy").unwrap();
    assert_err_names(read_npy(&text).unwrap_err(), &text, "magic");
}

#[test]
fn truncated_files_are_errors_naming_the_file() {
    let dir = TempDir::new("truncated");
    let png = dir.path("t.png");
    write_rgb_png(&png, &rgb8_image(16, 9, 3)).unwrap();
    let dpng = dir.path("td.png");
    write_depth_png(&dpng, &depth_map(16, 9, 3, 1.0), 1.0 / 256.0).unwrap();
    let tif = dir.path("t.tif");
    write_depth_tiff(&tif, &depth_map(16, 9, 3, 1.0)).unwrap();
    let rtif = dir.path("t.tiff");
    write_rgb_tiff(&rtif, &rgb8_image(16, 9, 3)).unwrap();
    let pfm = dir.path("t.pfm");
    write_pfm(&pfm, &depth_map(16, 9, 3, 1.0), Endian::Big).unwrap();

    for p in [&png, &dpng, &tif, &rtif, &pfm] {
        let full = std::fs::read(p).unwrap();
        for keep in [full.len() - 8, full.len() / 2, 12, 3, 0] {
            std::fs::write(p, &full[..keep]).unwrap();
            let result = if p == &png {
                read_rgb_png(p).map(|_| ())
            } else if p == &dpng {
                read_depth_png(p, 1.0 / 256.0).map(|_| ())
            } else if p == &tif {
                read_depth_tiff(p).map(|_| ())
            } else if p == &rtif {
                read_rgb_tiff(p).map(|_| ())
            } else {
                read_pfm(p).map(|_| ())
            };
            match result {
                Ok(()) => panic!(
                    "{} cut to {keep} of {} bytes was read",
                    p.display(),
                    full.len()
                ),
                Err(e) => assert_err_names(e, p, ""),
            }
        }
    }
    let pfm_msg = {
        let full_len = 4 * 16 * 9;
        let mut bytes = b"Pf\n9 16\n1.0\n".to_vec();
        bytes.resize(bytes.len() + full_len - 4, 0);
        std::fs::write(&pfm, bytes).unwrap();
        read_pfm(&pfm).unwrap_err()
    };
    assert_err_names(pfm_msg, &pfm, "truncated");
}

#[test]
fn wrong_content_and_missing_files() {
    let dir = TempDir::new("wrong");
    let txt = dir.path("notes.png");
    std::fs::write(&txt, "this is a text file, not a PNG\n").unwrap();
    assert_err_names(read_rgb_png(&txt).unwrap_err(), &txt, "not a readable PNG");
    assert_err_names(
        read_depth_png(&txt, 1.0).unwrap_err(),
        &txt,
        "not a readable PNG",
    );
    let ttxt = dir.path("notes.tif");
    std::fs::write(&ttxt, "this is a text file\n").unwrap();
    assert_err_names(
        read_depth_tiff(&ttxt).unwrap_err(),
        &ttxt,
        "not a readable TIFF",
    );
    let ptxt = dir.path("notes.pfm");
    std::fs::write(&ptxt, "P6\n2 2\n255\n").unwrap();
    assert_err_names(read_pfm(&ptxt).unwrap_err(), &ptxt, "magic");

    // An 8-bit RGB PNG is not a depth PNG.
    let rgb = dir.path("rgb.png");
    write_rgb_png(&rgb, &rgb8_image(2, 2, 0)).unwrap();
    assert_err_names(
        read_depth_png(&rgb, 1.0 / 256.0).unwrap_err(),
        &rgb,
        "16-bit grayscale",
    );

    let m = |f: &str| dir.path(f);
    assert_err_names(
        read_rgb_png(m("a.png")).unwrap_err(),
        &m("a.png"),
        "cannot open",
    );
    assert_err_names(
        read_depth_tiff(m("a.tif")).unwrap_err(),
        &m("a.tif"),
        "cannot open",
    );
    assert_err_names(
        read_pfm(m("a.pfm")).unwrap_err(),
        &m("a.pfm"),
        "cannot read",
    );
    assert_err_names(
        read_points_csv(m("a.csv")).unwrap_err(),
        &m("a.csv"),
        "cannot read",
    );
    assert_err_names(
        read_npy(m("a.npy")).unwrap_err(),
        &m("a.npy"),
        "cannot read",
    );
}

#[test]
fn writers_reject_bad_input_and_leave_no_file() {
    let dir = TempDir::new("bad_shape");
    let two = Tensor::from_vec(vec![0.5; 8], &[2, 2, 2]).unwrap();
    let p = dir.path("x.png");
    assert_err_names(write_rgb_png(&p, &two).unwrap_err(), &p, "[3, H, W]");
    assert_err_names(
        write_depth_png(&p, &two, 1.0 / 256.0).unwrap_err(),
        &p,
        "[1, H, W]",
    );
    assert_err_names(
        write_depth_png(&p, &depth_map(2, 2, 0, 1.0), 0.0).unwrap_err(),
        &p,
        "scale",
    );
    let t = dir.path("x.tif");
    assert_err_names(write_depth_tiff(&t, &two).unwrap_err(), &t, "[1, H, W]");
    let f = dir.path("x.pfm");
    assert_err_names(write_pfm(&f, &two, Endian::Little).unwrap_err(), &f, "[1|3");
    // A writer into a missing folder fails cleanly.
    let nowhere = dir.path("no/such/dir/x.png");
    assert_err_names(
        write_rgb_png(&nowhere, &rgb8_image(1, 1, 0)).unwrap_err(),
        &nowhere,
        "temporary",
    );
    assert_only_files(&dir, 0);
}

#[test]
fn writers_replace_existing_files() {
    let dir = TempDir::new("replace");
    let p = dir.path("d.tif");
    write_depth_tiff(&p, &depth_map(3, 5, 1, 1.0)).unwrap();
    write_depth_tiff(&p, &depth_map(7, 2, 2, 1.0)).unwrap();
    let (back, _) = read_depth_tiff(&p).unwrap();
    assert_eq!(back.shape(), &[1, 7, 2]);
    assert_only_files(&dir, 1);
}

#[test]
fn rgb_tiff_with_lzw_and_horizontal_predictor_like_flsea() {
    use ::tiff::encoder::{colortype, Compression, Predictor, TiffEncoder};
    let dir = TempDir::new("flsea_rgb");
    let p = dir.path("16233051861828957.tiff");
    let (h, w) = (5, 7);
    let img = rgb8_image(h, w, 42);
    let n = h * w;
    let mut interleaved = Vec::with_capacity(3 * n);
    for i in 0..n {
        for c in 0..3 {
            interleaved.push((img.data()[c * n + i] * 255.0).round() as u8);
        }
    }
    let file = std::fs::File::create(&p).unwrap();
    let mut enc = TiffEncoder::new(std::io::BufWriter::new(file))
        .unwrap()
        .with_compression(Compression::Lzw)
        .with_predictor(Predictor::Horizontal);
    enc.write_image::<colortype::RGB8>(w as u32, h as u32, &interleaved)
        .unwrap();
    drop(enc);
    let back = read_rgb_tiff(&p).unwrap();
    assert_eq!(back.shape(), &[3, h, w]);
    assert_eq!(back.data(), img.data());
}

#[test]
fn depth_tiff_reader_masks_non_finite_and_non_positive_values() {
    use ::tiff::encoder::{colortype, TiffEncoder};
    // Written by the tiff crate directly, so the file really holds NaN, ±inf, 0 and negatives.
    let dir = TempDir::new("tiff_raw_invalid");
    let p = dir.path("raw.tif");
    let raw = [
        1.25f32,
        f32::NAN,
        0.0,
        -2.0,
        f32::INFINITY,
        f32::NEG_INFINITY,
        9.75,
        1e-30,
    ];
    let file = std::fs::File::create(&p).unwrap();
    let mut enc = TiffEncoder::new(std::io::BufWriter::new(file)).unwrap();
    enc.write_image::<colortype::Gray32Float>(4, 2, &raw)
        .unwrap();
    drop(enc);
    let (depth, mask) = read_depth_tiff(&p).unwrap();
    assert_eq!(depth.shape(), &[1, 2, 4]);
    assert_eq!(mask.data(), &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0]);
    assert_eq!(depth.data(), &[1.25, 0.0, 0.0, 0.0, 0.0, 0.0, 9.75, 1e-30]);
}

#[test]
fn jpeg_decodes_within_compression_loss_and_names_corrupt_files() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let img = read_rgb(dir.join("gradient.jpg")).unwrap();
    let src = std::fs::read(dir.join("gradient.rgb")).unwrap();
    assert_eq!(img.shape(), &[3, 12, 20]);
    let n = 12 * 20;
    let mut worst = 0.0f32;
    for i in 0..n {
        for c in 0..3 {
            let want = src[i * 3 + c] as f32 / 255.0;
            worst = worst.max((img.data()[c * n + i] - want).abs());
        }
    }
    assert!(worst < 12.0 / 255.0, "worst JPEG error {worst}");
    // Progressive with 4:2:0 chroma: the chroma is smoothed, so the bound is looser.
    let prog = read_rgb(dir.join("gradient_progressive.jpg")).unwrap();
    assert_eq!(prog.shape(), &[3, 12, 20]);
    let luma = |d: &[f32], i: usize| 0.299 * d[i] + 0.587 * d[n + i] + 0.114 * d[2 * n + i];
    let src_f: Vec<f32> = (0..3 * n)
        .map(|k| src[(k % n) * 3 + k / n] as f32 / 255.0)
        .collect();
    let worst_luma = (0..n)
        .map(|i| (luma(prog.data(), i) - luma(&src_f, i)).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst_luma < 12.0 / 255.0,
        "worst progressive luma error {worst_luma}"
    );
    // Grayscale: the same value in all three channels.
    let gray = read_rgb(dir.join("gradient_gray.jpg")).unwrap();
    let gsrc = std::fs::read(dir.join("gradient_gray.raw")).unwrap();
    assert_eq!(gray.shape(), &[3, 12, 20]);
    let g = gray.data();
    for i in 0..n {
        assert!(g[i] == g[n + i] && g[i] == g[2 * n + i], "gray pixel {i}");
        assert!(
            (g[i] - gsrc[i] as f32 / 255.0).abs() < 8.0 / 255.0,
            "gray pixel {i}"
        );
    }
    let t = TempDir::new("jpeg");
    let bad = t.path("bad.jpg");
    let bytes = std::fs::read(dir.join("gradient.jpg")).unwrap();
    std::fs::write(&bad, &bytes[..40]).unwrap();
    let err = read_rgb(&bad).err().unwrap().to_string();
    assert!(err.contains("bad.jpg"), "{err}");
    let err = read_rgb(t.path("x.bmp")).err().unwrap().to_string();
    assert!(err.contains("unknown image extension"), "{err}");
}

#[test]
fn gray_png_keeps_bit_depth_and_masks_are_binary() {
    let t = TempDir::new("gray");
    let img = Tensor::from_vec(vec![0.0, 1.0, 254.6, 255.0, 17.0, 0.0], &[1, 2, 3]).unwrap();
    write_gray8_png(t.path("g.png"), &img).unwrap();
    let (back, bits) = read_gray_png(t.path("g.png")).unwrap();
    assert_eq!(bits, 8);
    assert_eq!(back.data(), &[0.0, 1.0, 255.0, 255.0, 17.0, 0.0]);
    let mask = read_mask_png(t.path("g.png")).unwrap();
    assert_eq!(mask.data(), &[0.0, 1.0, 1.0, 1.0, 1.0, 0.0]);
    write_depth_png(t.path("d.png"), &img, 1.0).unwrap();
    assert_eq!(read_gray_png(t.path("d.png")).unwrap().1, 16);
}
