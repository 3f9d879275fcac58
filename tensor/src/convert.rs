//! Conversions between tensors and storage formats: `f16`/`bf16` (through `half`), `u8`/`u16` image
//! data, and little-endian bytes (through `bytemuck`) for file formats such as safetensors.

use half::{bf16, f16};

use crate::tensor::numel;
use crate::{ensure, Float, Result, Tensor};

impl<T: Float> Tensor<T> {
    /// The elements rounded to IEEE half precision.
    pub fn to_f16(&self) -> Vec<f16> {
        self.data()
            .iter()
            .map(|&v| f16::from_f64(v.to_f64()))
            .collect()
    }

    /// The elements rounded to bfloat16.
    pub fn to_bf16(&self) -> Vec<bf16> {
        self.data()
            .iter()
            .map(|&v| bf16::from_f64(v.to_f64()))
            .collect()
    }

    /// A tensor from half-precision values (exact widening).
    pub fn from_f16(data: &[f16], shape: &[usize]) -> Result<Self> {
        Self::from_vec(
            data.iter().map(|v| T::from_f32(v.to_f32())).collect(),
            shape,
        )
    }

    /// A tensor from bfloat16 values (exact widening).
    pub fn from_bf16(data: &[bf16], shape: &[usize]) -> Result<Self> {
        Self::from_vec(
            data.iter().map(|v| T::from_f32(v.to_f32())).collect(),
            shape,
        )
    }

    /// A tensor from 8-bit image data, each value multiplied by `scale` (e.g. `1/255` for [0, 1]).
    pub fn from_u8(data: &[u8], shape: &[usize], scale: f64) -> Result<Self> {
        Self::from_vec(
            data.iter()
                .map(|&v| T::from_f64(v as f64 * scale))
                .collect(),
            shape,
        )
    }

    /// A tensor from 16-bit data (e.g. depth PNGs), each value multiplied by `scale` (`1/256` for KITTI).
    pub fn from_u16(data: &[u16], shape: &[usize], scale: f64) -> Result<Self> {
        Self::from_vec(
            data.iter()
                .map(|&v| T::from_f64(v as f64 * scale))
                .collect(),
            shape,
        )
    }

    /// `round(v / scale)` saturated to `0..=255`; NaN becomes 0.
    pub fn to_u8(&self, scale: f64) -> Vec<u8> {
        self.data()
            .iter()
            .map(|&v| quantise(v.to_f64() / scale, 255.0) as u8)
            .collect()
    }

    /// `round(v / scale)` saturated to `0..=65535`; NaN becomes 0 (the "invalid" code of depth PNGs).
    pub fn to_u16(&self, scale: f64) -> Vec<u16> {
        self.data()
            .iter()
            .map(|&v| quantise(v.to_f64() / scale, 65535.0) as u16)
            .collect()
    }

    /// The elements as little-endian bytes (a copy).
    pub fn to_le_bytes(&self) -> Vec<u8> {
        if cfg!(target_endian = "little") {
            bytemuck::cast_slice(self.data()).to_vec()
        } else {
            self.data()
                .iter()
                .flat_map(|v| {
                    bytemuck::bytes_of(v)
                        .iter()
                        .rev()
                        .copied()
                        .collect::<Vec<_>>()
                })
                .collect()
        }
    }

    /// A tensor from little-endian bytes of `T` (any alignment).
    pub fn from_le_bytes(bytes: &[u8], shape: &[usize]) -> Result<Self> {
        let size = std::mem::size_of::<T>();
        ensure!(
            bytes.len() == numel(shape) * size,
            "from_le_bytes",
            "{} bytes do not hold shape {shape:?} of {} ({} bytes expected)",
            bytes.len(),
            T::NAME,
            numel(shape) * size
        );
        let mut data = vec![T::ZERO; numel(shape)];
        let dst: &mut [u8] = bytemuck::cast_slice_mut(&mut data);
        dst.copy_from_slice(bytes);
        if cfg!(target_endian = "big") {
            for chunk in dst.chunks_mut(size) {
                chunk.reverse();
            }
        }
        Self::from_vec(data, shape)
    }
}

fn quantise(v: f64, max: f64) -> f64 {
    if v.is_nan() {
        0.0
    } else {
        v.round().clamp(0.0, max)
    }
}
