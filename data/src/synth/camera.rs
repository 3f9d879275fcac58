//! The pinhole camera: intrinsics scaled from a real sensor, a pose, camera rays and projection.
//!
//! Frames: the world is y-up; the camera frame is x right, y down, z forward (OpenCV). Pixel
//! centres sit at integer coordinates, so pixel `(row, col)` looks along `((col − cx)/fx,
//! (row − cy)/fy, 1)` in the camera frame. Because that direction has camera `z = 1`, the ray
//! parameter of a hit is its depth along the optical axis.

use super::geometry::{v3, Ray, Vec3};
use crate::sample::Intrinsics;

/// A real sensor's intrinsics at its native resolution.
#[derive(Clone, Copy, Debug)]
pub struct SensorIntrinsics {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Native height, pixels.
    pub height: usize,
    /// Native width, pixels.
    pub width: usize,
}

impl SensorIntrinsics {
    /// Intrinsics of an `height × width` image made from the native image by a centred crop to
    /// the target aspect ratio followed by a resize (so the focal lengths keep their ratio and the
    /// field of view is that of the crop).
    pub fn scaled(&self, height: usize, width: usize) -> Intrinsics {
        let (h0, w0) = (self.height as f64, self.width as f64);
        let (h, w) = (height.max(1) as f64, width.max(1) as f64);
        let (s, x0, y0) = if w / h > w0 / h0 {
            // Target is wider: keep the full width, crop rows.
            let s = w / w0;
            (s, 0.0, (h0 - h / s) * 0.5)
        } else {
            let s = h / h0;
            (s, (w0 - w / s) * 0.5, 0.0)
        };
        Intrinsics {
            fx: self.fx * s,
            fy: self.fy * s,
            cx: (self.cx - x0 + 0.5) * s - 0.5,
            cy: (self.cy - y0 + 0.5) * s - 0.5,
        }
    }
}

/// NYU Depth v2 (Kinect v1) colour camera at 480×640.
pub const NYU: SensorIntrinsics = SensorIntrinsics {
    fx: 518.86,
    fy: 519.47,
    cx: 325.58,
    cy: 253.74,
    height: 480,
    width: 640,
};

/// KITTI left colour camera (P2) at 375×1242.
pub const KITTI: SensorIntrinsics = SensorIntrinsics {
    fx: 721.54,
    fy: 721.54,
    cx: 609.56,
    cy: 172.85,
    height: 375,
    width: 1242,
};

/// AirSim's default scene camera: 90° horizontal field of view at 480×640.
pub const AIRSIM: SensorIntrinsics = SensorIntrinsics {
    fx: 320.0,
    fy: 320.0,
    cx: 319.5,
    cy: 239.5,
    height: 480,
    width: 640,
};

/// An underwater camera like FLSea's (about 70° horizontal field of view) at 480×640.
pub const FLSEA: SensorIntrinsics = SensorIntrinsics {
    fx: 457.0,
    fy: 457.0,
    cx: 319.5,
    cy: 239.5,
    height: 480,
    width: 640,
};

/// TransCG's RealSense D435 colour camera at 720×1280.
pub const TRANSCG: SensorIntrinsics = SensorIntrinsics {
    fx: 908.0,
    fy: 908.0,
    cx: 640.0,
    cy: 360.0,
    height: 720,
    width: 1280,
};

/// A posed pinhole camera.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    /// Focal length x, pixels.
    pub fx: f32,
    /// Focal length y, pixels.
    pub fy: f32,
    /// Principal point column, pixels.
    pub cx: f32,
    /// Principal point row, pixels.
    pub cy: f32,
    /// Optical centre in the world.
    pub pos: Vec3,
    /// Camera x axis (image right) in the world.
    pub right: Vec3,
    /// Camera y axis (image down) in the world.
    pub down: Vec3,
    /// Camera z axis (optical axis) in the world.
    pub fwd: Vec3,
}

impl Camera {
    /// A camera at `pos` with heading `yaw` (radians about world up, 0 = looking along +z),
    /// `pitch` (radians, positive looks up) and `roll` (radians about the optical axis).
    pub fn from_ypr(k: &Intrinsics, pos: Vec3, yaw: f32, pitch: f32, roll: f32) -> Camera {
        let fwd = v3(
            yaw.sin() * pitch.cos(),
            pitch.sin(),
            yaw.cos() * pitch.cos(),
        );
        Camera::from_forward(k, pos, fwd, roll)
    }

    /// A camera at `pos` looking at `target`, rolled by `roll` radians.
    pub fn look_at(k: &Intrinsics, pos: Vec3, target: Vec3, roll: f32) -> Camera {
        Camera::from_forward(k, pos, target - pos, roll)
    }

    fn from_forward(k: &Intrinsics, pos: Vec3, fwd: Vec3, roll: f32) -> Camera {
        let fwd = fwd.normalize();
        let mut right = v3(0.0, 1.0, 0.0).cross(fwd).normalize();
        if right.length() < 0.5 {
            right = v3(1.0, 0.0, 0.0);
        }
        // x × z = −y: with y up, right × forward points down.
        let down = right.cross(fwd);
        let (s, c) = roll.sin_cos();
        let (right, down) = (right * c + down * s, down * c - right * s);
        Camera {
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            pos,
            right,
            down,
            fwd,
        }
    }

    /// The ray through pixel centre `(row, col)`; its parameter `t` is depth along the axis.
    pub fn ray(&self, row: f32, col: f32) -> Ray {
        let x = (col - self.cx) / self.fx;
        let y = (row - self.cy) / self.fy;
        Ray {
            o: self.pos,
            d: self.right * x + self.down * y + self.fwd,
        }
    }

    /// World point to camera coordinates `(x, y, z)`.
    pub fn to_camera(&self, p: Vec3) -> Vec3 {
        let q = p - self.pos;
        v3(q.dot(self.right), q.dot(self.down), q.dot(self.fwd))
    }

    /// Projects a world point: `(row, col, depth)` in continuous pixel coordinates, or `None`
    /// when the point is behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        let c = self.to_camera(p);
        if c.z <= 1e-4 {
            return None;
        }
        Some((
            self.fy * c.y / c.z + self.cy,
            self.fx * c.x / c.z + self.cx,
            c.z,
        ))
    }
}
