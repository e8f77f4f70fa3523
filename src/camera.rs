//! The pinhole camera, and the camera view of a per-patch solution.
//!
//! Input: the scene's [`Camera`], the patches and one value per patch;
//! output: an [`Image`] whose pixels average, box-filtered over the pixel,
//! the values of the patches seen through it (DESIGN "The bounce-by-bounce
//! cross-check": what the discrete-chain camera render converges to). Only
//! front sides radiate: a ray that meets a back face sees 0.

use crate::accel::{Accel, PrimShape, Primitive};
use crate::patches::{PatchId, PatchSet};
use crate::radiance::{Rgb, CHANNELS};
use crate::scene::{Camera, Scene, Shape, SurfaceId};
use glam::{DVec3, Vec3A};
use rayon::prelude::*;

/// A linear-RGB f32 image, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pixels, row-major.
    pub data: Vec<[f32; 3]>,
}

impl Image {
    /// A black image.
    pub fn new(width: u32, height: u32) -> Self {
        Image {
            width,
            height,
            data: vec![[0.0f32; 3]; width as usize * height as usize],
        }
    }

    /// Mean of each channel over all pixels.
    pub fn mean(&self) -> Rgb {
        let mut m = Rgb::ZERO;
        for p in &self.data {
            for c in 0..CHANNELS {
                m[c] += p[c] as f64;
            }
        }
        m.map(|x| x / self.data.len().max(1) as f64)
    }
}

/// Camera rays: origin and unit direction for image-plane position
/// (x, y) in pixels (fractional; (0,0) is the top-left corner).
#[derive(Clone, Copy, Debug)]
pub struct RayGen {
    eye: DVec3,
    forward: DVec3,
    right: DVec3,
    up: DVec3,
    width: f64,
    height: f64,
    tan_half: f64,
}

impl RayGen {
    /// Frame of a camera; the field of view spans the smaller image axis.
    pub fn new(cam: &Camera) -> Self {
        let forward = (cam.look_at - cam.eye).normalize();
        let right = forward.cross(cam.up).normalize();
        let up = right.cross(forward);
        RayGen {
            eye: cam.eye,
            forward,
            right,
            up,
            width: cam.resolution[0] as f64,
            height: cam.resolution[1] as f64,
            tan_half: (cam.fov_deg.to_radians() * 0.5).tan(),
        }
    }

    /// The ray through image position (x, y).
    pub fn ray(&self, x: f64, y: f64) -> (DVec3, DVec3) {
        let s = self.width.min(self.height);
        let px = (2.0 * x - self.width) / s * self.tan_half;
        let py = (self.height - 2.0 * y) / s * self.tan_half;
        let d = (self.forward + self.right * px + self.up * py).normalize();
        (self.eye, d)
    }
}

/// The accelerator over a scene's surfaces (primitive id = surface index).
pub fn scene_accel(scene: &Scene) -> Accel {
    let prims: Vec<Primitive> = scene
        .surfaces
        .iter()
        .enumerate()
        .map(|(k, s)| Primitive {
            shape: match s.shape {
                Shape::Quad { origin, u, v } => PrimShape::Quad { origin, u, v },
                Shape::Triangle {
                    vertices: [a, b, c],
                } => PrimShape::Triangle { a, b, c },
            },
            id: k as u32,
        })
        .collect();
    Accel::build(&prims)
}

/// The patch seen along a ray, if a front side is hit.
pub fn patch_along(accel: &Accel, patches: &PatchSet, o: DVec3, d: DVec3) -> Option<PatchId> {
    let hit = accel.closest_hit(o.as_vec3a(), d.as_vec3a(), f32::INFINITY, u32::MAX)?;
    hit.front
        .then(|| patches.locate(SurfaceId(hit.id), hit.s as f64, hit.t_param as f64))
}

/// Camera view of per-patch values: each pixel averages `sub × sub`
/// stratified sample positions (a box filter), each showing the value of the
/// patch hit. Deterministic (no randomness: the positions are cell centres).
pub fn view_patch_values(
    scene: &Scene,
    cam: &Camera,
    patches: &PatchSet,
    values: &[Rgb],
    sub: u32,
) -> Image {
    view_by(scene, cam, sub, |accel, o, d| {
        patch_along(accel, patches, o, d).map(|p| values[p.0 as usize])
    })
}

/// Camera view of per-cell values of the directional operator
/// (docs/directional.md (D9)): each sample shows the cell of the patch hit
/// that holds the direction back to the eye; a mirror patch reflects the
/// ray (times its Fresnel reflectance, at most 8 times) and shows what the
/// reflected ray meets. Deterministic, like [`view_patch_values`].
pub fn view_cell_values(
    scene: &Scene,
    cam: &Camera,
    patches: &PatchSet,
    layout: &crate::operator::directional::CellLayout,
    values: &[Rgb],
    sub: u32,
) -> Image {
    view_by(scene, cam, sub, |accel, mut o, mut d| {
        let (mut weight, mut exclude) = (Rgb::ONE, u32::MAX);
        for _ in 0..8 {
            let hit = accel.closest_hit(o.as_vec3a(), d.as_vec3a(), f32::INFINITY, exclude)?;
            let p = patches
                .locate(SurfaceId(hit.id), hit.s as f64, hit.t_param as f64)
                .0 as usize;
            let n = patches.patches[p].normal;
            match &scene.material_of(SurfaceId(hit.id)).bsdf {
                Some(crate::bsdf::Bsdf::Conductor(c)) if hit.front => {
                    weight *= c.reflectance(-d.dot(n));
                    o += d * hit.t as f64;
                    d -= 2.0 * d.dot(n) * n;
                    exclude = hit.id;
                }
                _ => return layout.cell_towards(p, -d).map(|c| values[c] * weight),
            }
        }
        None
    })
}

/// The box-filtered camera view of `look` (the value seen along a ray, or
/// nothing): `sub × sub` stratified positions per pixel, cell centres.
fn view_by(
    scene: &Scene,
    cam: &Camera,
    sub: u32,
    look: impl Fn(&Accel, DVec3, DVec3) -> Option<Rgb> + Sync,
) -> Image {
    let accel = scene_accel(scene);
    let gen = RayGen::new(cam);
    let (w, h) = (cam.resolution[0], cam.resolution[1]);
    let mut img = Image::new(w, h);
    let sub = sub.max(1);
    img.data.par_iter_mut().enumerate().for_each(|(k, px)| {
        let (x, y) = ((k as u32 % w) as f64, (k as u32 / w) as f64);
        let mut acc = [0.0f64; 3];
        for j in 0..sub {
            for i in 0..sub {
                let (o, d) = gen.ray(
                    x + (i as f64 + 0.5) / sub as f64,
                    y + (j as f64 + 0.5) / sub as f64,
                );
                if let Some(v) = look(&accel, o, d) {
                    for c in 0..CHANNELS {
                        acc[c] += v[c];
                    }
                }
            }
        }
        let n = (sub * sub) as f64;
        *px = [
            (acc[0] / n) as f32,
            (acc[1] / n) as f32,
            (acc[2] / n) as f32,
        ];
    });
    img
}

/// Converts a direction to the accelerator's f32 type (the one place
/// geometry leaves f64 outside [`crate::accel`]).
pub fn to_f32(v: DVec3) -> Vec3A {
    v.as_vec3a()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::patches::{discretise, Discretisation};
    use crate::scene::builtin;

    #[test]
    fn cornell_view_has_the_red_wall_on_the_left() {
        let s = builtin::cornell();
        let p = discretise(&s, Discretisation::Count(200)).unwrap();
        // Value = albedo: the left edge must be red, the right edge green.
        let vals: Vec<Rgb> = p.patches.iter().map(|q| q.albedo).collect();
        let mut cam = s.camera.clone().unwrap();
        cam.resolution = [32, 32];
        let img = view_patch_values(&s, &cam, &p, &vals, 1);
        let left = img.data[16 * 32 + 1];
        let right = img.data[16 * 32 + 30];
        assert!(left[0] > 0.5 && left[1] < 0.1, "left {left:?}");
        assert!(right[1] > 0.3 && right[0] < 0.2, "right {right:?}");
    }
}
