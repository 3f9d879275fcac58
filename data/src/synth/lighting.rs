//! Lighting: a directional sun plus ambient light, Lambertian shading and a specular highlight.

use super::geometry::{v3, Vec3};

/// Scene lighting.
#[derive(Clone, Copy, Debug)]
pub struct Light {
    /// Unit direction towards the sun.
    pub sun_dir: Vec3,
    /// Sun radiance (RGB).
    pub sun: Vec3,
    /// Ambient radiance (RGB).
    pub ambient: Vec3,
    /// Whether objects cast shadows (shadow rays against bounded objects only).
    pub shadows: bool,
}

impl Light {
    /// A sun at `elevation` and `azimuth` radians with the given colours.
    pub fn sun_at(elevation: f32, azimuth: f32, sun: Vec3, ambient: Vec3, shadows: bool) -> Light {
        Light {
            sun_dir: v3(
                azimuth.sin() * elevation.cos(),
                elevation.sin(),
                azimuth.cos() * elevation.cos(),
            ),
            sun,
            ambient,
            shadows,
        }
    }

    /// Lambertian radiance of a surface with colour `albedo` and unit normal `n`; `lit` is 1 in
    /// sunlight and 0 in shadow. A small hemispheric term brightens up-facing surfaces.
    pub fn lambert(&self, albedo: Vec3, n: Vec3, lit: f32) -> Vec3 {
        let diffuse = n.dot(self.sun_dir).max(0.0) * lit;
        let sky = 0.75 + 0.25 * n.y;
        albedo.hadamard(self.ambient * sky + self.sun * diffuse)
    }

    /// Blinn–Phong specular intensity for view direction `view` (unit, from the eye to the
    /// surface) and unit normal `n`.
    pub fn specular(&self, view: Vec3, n: Vec3, power: f32) -> f32 {
        let h = (self.sun_dir - view).normalize();
        n.dot(h).max(0.0).powf(power)
    }
}
