//! Stage 1 of the pipeline: the scene model.
//!
//! A scene is a list of planar convex surfaces (parallelograms and triangles),
//! each with a diffuse material (albedo ρ, emitted radiance Le, linear RGB),
//! and an optional pinhole camera. Surfaces are one-sided: they emit and
//! reflect on the front side only (DESIGN "The mathematics"). Scenes come from
//! TOML files ([`file`]) or from the built-ins ([`builtin`]); both end in
//! [`Scene::validate`], so every later stage may assume a well-formed scene.

pub mod builtin;
pub mod coincident;
pub mod file;
pub use file::mesh;

use crate::error::{Error, Result};
use crate::radiance::Rgb;
use glam::DVec3;

/// Largest |coordinate| of a point, edge or size, scene units. Geometry is
/// traced in f32 (max 3.4e38): with coordinates within ±1e15 the squared
/// lengths (≤ 3·(2e15)² ≈ 1.2e31), areas, and the BVH's summed surface areas
/// (≤ 2.4e31 per node, times a million primitives) stay finite in f32 with
/// a margin of 10; in f64, the form factors' r⁴ (≈ 1.4e62) stays far from
/// overflow. Beyond it, products overflowed (a plate at y = 1e308 hung the
/// quadrature on infinities).
pub const MAX_COORDINATE: f64 = 1e15;

/// Largest emitted radiance, point-light intensity or sky radiance per
/// channel. Images are f32 (max 3.4e38) and the operator's sums f64:
/// radiance reaches Le/(1 − ρ(K)), ≤ 1e24 for any ρ(K) ≤ 0.9999 that
/// converges in practice, and a pixel's second moment (≤ 1e48) is
/// accumulated in f64, so everything written stays finite with 14 orders to
/// spare; emission beyond f32 (1e39) made NaN pixels and null residuals.
pub const MAX_EMISSION: f64 = 1e20;

/// Index of a material in [`Scene::materials`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MaterialId(pub u32);

/// Index of a surface in [`Scene::surfaces`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SurfaceId(pub u32);

/// A diffuse material.
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    /// Name used by surfaces to refer to it.
    pub name: String,
    /// Diffuse reflectance ρ per channel, 0..=1 (up to any value with
    /// `allow_nonphysical`, for stability experiments).
    pub albedo: Rgb,
    /// Emitted radiance Le per channel, W/(m²·sr), ≥ 0.
    pub emission: Rgb,
    /// A non-diffuse BSDF (Mitsuba 3's plugins, [`crate::bsdf`]); `None`
    /// for the diffuse reflector with reflectance `albedo`, the one the
    /// patch operator represents. With a BSDF, `albedo` holds its
    /// normal-incidence albedo, for previews only.
    pub bsdf: Option<crate::bsdf::Bsdf>,
}

impl Material {
    /// True for the diffuse reflector (the operator's materials).
    pub fn is_diffuse(&self) -> bool {
        self.bsdf.is_none()
    }
}

/// Planar convex shapes; the front side is the side the normal points to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Parallelogram with corners origin, origin+u, origin+u+v, origin+v;
    /// front normal normalize(u × v).
    Quad {
        /// First corner.
        origin: DVec3,
        /// First edge.
        u: DVec3,
        /// Second edge.
        v: DVec3,
    },
    /// Triangle a, b, c; front normal by the right-hand rule.
    Triangle {
        /// Vertices in counter-clockwise order seen from the front.
        vertices: [DVec3; 3],
    },
}

impl Shape {
    /// Area in scene units².
    pub fn area(&self) -> f64 {
        match self {
            Shape::Quad { u, v, .. } => u.cross(*v).length(),
            Shape::Triangle {
                vertices: [a, b, c],
            } => 0.5 * (*b - *a).cross(*c - *a).length(),
        }
    }

    /// Unnormalised normal (its length is the area for a quad, twice it for a triangle).
    fn raw_normal(&self) -> DVec3 {
        match self {
            Shape::Quad { u, v, .. } => u.cross(*v),
            Shape::Triangle {
                vertices: [a, b, c],
            } => (*b - *a).cross(*c - *a),
        }
    }

    /// Unit front normal; `None` for a degenerate shape.
    pub fn try_normal(&self) -> Option<DVec3> {
        self.raw_normal().try_normalize()
    }

    /// Corners in order (3 or 4).
    pub fn corners(&self) -> Vec<DVec3> {
        match *self {
            Shape::Quad { origin, u, v } => vec![origin, origin + u, origin + u + v, origin + v],
            Shape::Triangle { vertices } => vertices.to_vec(),
        }
    }

    /// Length of the longest edge.
    pub fn max_edge(&self) -> f64 {
        let c = self.corners();
        (0..c.len())
            .map(|k| (c[(k + 1) % c.len()] - c[k]).length())
            .fold(0.0, f64::max)
    }
}

/// A surface of the scene: a shape with a material.
#[derive(Clone, Debug, PartialEq)]
pub struct Surface {
    /// Name (patches keep the name of their surface).
    pub name: String,
    /// Geometry.
    pub shape: Shape,
    /// Its material.
    pub material: MaterialId,
}

/// A pinhole camera.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Eye position.
    pub eye: DVec3,
    /// Point the camera looks at.
    pub look_at: DVec3,
    /// Up direction (need not be orthogonal to the view direction).
    pub up: DVec3,
    /// Field of view in degrees along the smaller image axis, in (0, 180).
    pub fov_deg: f64,
    /// Image size in pixels, [width, height].
    pub resolution: [u32; 2],
}

impl Default for Camera {
    fn default() -> Self {
        Camera {
            eye: DVec3::new(0.0, 0.0, 3.9),
            look_at: DVec3::ZERO,
            up: DVec3::Y,
            fov_deg: 39.3077,
            resolution: [256, 256],
        }
    }
}

/// A whole scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Where it came from: a file path or `builtin:NAME`.
    pub source: String,
    /// Materials, referred to by [`MaterialId`].
    pub materials: Vec<Material>,
    /// Surfaces, referred to by [`SurfaceId`].
    pub surfaces: Vec<Surface>,
    /// Camera, if the scene has one.
    pub camera: Option<Camera>,
    /// Point lights (delta lights: found only by light sampling).
    pub point_lights: Vec<PointLight>,
    /// Light from infinitely far away for rays that leave the scene
    /// (`[environment]`); `None`: a ray that leaves finds nothing.
    pub environment: Option<crate::environment::Environment>,
}

/// An isotropic point light.
#[derive(Clone, Debug, PartialEq)]
pub struct PointLight {
    /// Position.
    pub position: DVec3,
    /// Radiant intensity per channel, W/sr (power = 4π · intensity).
    pub intensity: Rgb,
}

impl Scene {
    /// The material of a surface.
    pub fn material_of(&self, s: SurfaceId) -> &Material {
        &self.materials[self.surfaces[s.0 as usize].material.0 as usize]
    }

    /// Total surface area.
    pub fn total_area(&self) -> f64 {
        self.surfaces.iter().map(|s| s.shape.area()).sum()
    }

    /// Checks what every later stage relies on: finite numbers, non-degenerate
    /// shapes, albedo in [0, 1] (unless `allow_nonphysical`), emission ≥ 0, at
    /// least one surface, a sensible camera.
    pub fn validate(&self, allow_nonphysical: bool) -> Result<()> {
        let err = |field: String, reason: String| Error::Scene {
            file: self.source.clone(),
            field,
            reason,
        };
        if self.surfaces.is_empty() {
            return Err(err(
                "quad/triangle/box/mesh".into(),
                "the scene has no surfaces; add at least one [[quad]], [[triangle]], [[box]] or [[mesh]]"
                    .into(),
            ));
        }
        for m in &self.materials {
            let field = |k: &str| format!("materials.{}.{k}", m.name);
            for (c, &a) in m.albedo.iter().enumerate() {
                if !a.is_finite() {
                    return Err(err(
                        field("albedo"),
                        format!("component {c} is {a}; albedo must be a finite number in [0, 1]"),
                    ));
                }
                if a < 0.0 {
                    return Err(err(
                        field("albedo"),
                        format!("component {c} is {a}; albedo must lie in [0, 1]"),
                    ));
                }
                if a > 1.0 && !allow_nonphysical {
                    return Err(err(field("albedo"), format!("component {c} is {a} > 1, which creates energy; albedo must lie in [0, 1] (pass --allow-nonphysical to study a divergent scene on purpose)")));
                }
            }
            for (c, &e) in m.emission.iter().enumerate() {
                if !e.is_finite() || e < 0.0 {
                    return Err(err(
                        field("emission"),
                        format!("component {c} is {e}; emission must be a finite number ≥ 0"),
                    ));
                }
                if e > MAX_EMISSION {
                    return Err(err(
                        field("emission"),
                        format!("component {c} is {e:e}: {}", file::EMISSION_RANGE),
                    ));
                }
            }
        }
        for (k, s) in self.surfaces.iter().enumerate() {
            let name = format!("surface {k} (`{}`)", s.name);
            for p in s.shape.corners() {
                if !p.is_finite() {
                    return Err(err(
                        name,
                        format!("a corner is {p}; coordinates must be finite"),
                    ));
                }
                if p.abs().max_element() > MAX_COORDINATE {
                    return Err(err(
                        name,
                        format!("a corner is at {p}: {}", file::COORDINATE_RANGE),
                    ));
                }
            }
            let area = s.shape.area();
            let scale = s.shape.max_edge().max(f64::MIN_POSITIVE);
            if area <= 1e-12 * scale * scale || s.shape.try_normal().is_none() {
                let what = match s.shape {
                    Shape::Quad { .. } => {
                        "a zero-area quad: u and v must be non-zero and not parallel"
                    }
                    Shape::Triangle { .. } => {
                        "a degenerate triangle: its three vertices must not be collinear"
                    }
                };
                return Err(err(name, what.into()));
            }
            if s.material.0 as usize >= self.materials.len() {
                return Err(err(name, "refers to a material that does not exist".into()));
            }
        }
        for (k, l) in self.point_lights.iter().enumerate() {
            if !l.position.is_finite()
                || l.position.abs().max_element() > MAX_COORDINATE
                || l.intensity
                    .iter()
                    .any(|x| !x.is_finite() || *x < 0.0 || *x > MAX_EMISSION)
            {
                return Err(err(
                    format!("point_light[{k}]"),
                    format!("position must be within ±{MAX_COORDINATE:e} and intensity in [0, {MAX_EMISSION:e}] per channel"),
                ));
            }
        }
        if let Some(c) = &self.camera {
            let dir = c.look_at - c.eye;
            let bound = MAX_COORDINATE;
            for (f, p) in [("eye", c.eye), ("look_at", c.look_at), ("up", c.up)] {
                if !(p.is_finite() && p.abs().max_element() <= bound) {
                    return Err(err(
                        format!("camera.{f}"),
                        format!("{p}: {}", file::COORDINATE_RANGE),
                    ));
                }
            }
            if dir.length() == 0.0 {
                return Err(err(
                    "camera.look_at".into(),
                    format!("equals camera.eye ({}): the camera has no view direction; move look_at to the point the camera should look at", c.eye),
                ));
            }
            if c.up.length() == 0.0
                || dir.cross(c.up).length() <= 1e-12 * dir.length() * c.up.length()
            {
                return Err(err("camera.up".into(), format!("{} is zero or parallel to the view direction look_at − eye = {dir}; give an up direction across it, e.g. [0, 1, 0] for a horizontal view", c.up)));
            }
            if !(c.fov_deg > 0.0 && c.fov_deg < 180.0) {
                return Err(err(
                    "camera.fov_deg".into(),
                    format!("{} is outside (0, 180) degrees", c.fov_deg),
                ));
            }
            if c.resolution[0] == 0
                || c.resolution[1] == 0
                || c.resolution[0] > 16384
                || c.resolution[1] > 16384
            {
                return Err(err(
                    "camera.resolution".into(),
                    format!("{:?}: width and height must be in 1..=16384", c.resolution),
                ));
            }
        }
        Ok(())
    }
}

/// The most surfaces a command can take, and why: each surface is at least
/// one patch, so a scene with more surfaces than patches fit in memory is
/// refused whatever `--patches` says.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceLimit {
    /// Surfaces accepted.
    pub max: usize,
    /// Why no more, e.g. "51,426 patches need 19.7 GiB …"; ends the message.
    pub why: String,
}

impl SurfaceLimit {
    /// `Err` naming `file` when `count` surfaces (`detail` says of which
    /// kind) are more than the limit.
    pub fn check(&self, file: &str, count: usize, detail: &str) -> Result<()> {
        if count <= self.max {
            return Ok(());
        }
        Err(Error::Scene {
            file: file.into(),
            field: "(file)".into(),
            reason: format!(
                "refused: {count} surfaces{detail}, and every surface is at least one patch, so --patches cannot bring the count below {count}; {}; at most {} surfaces fit: split the scene or merge surfaces",
                self.why, self.max
            ),
        })
    }
}

/// Loads a scene by name: a built-in (`cornell`, `furnace`, `plates`,
/// `corner`) with `key=value` parameters, or else a TOML file path.
pub fn load_scene(
    name_or_path: &str,
    params: &[(String, String)],
    allow_nonphysical: bool,
) -> Result<Scene> {
    load_scene_within(name_or_path, params, allow_nonphysical, None)
}

/// [`load_scene`] refusing, early, a scene file with more surfaces than
/// `limit` (a command's memory) allows.
pub fn load_scene_within(
    name_or_path: &str,
    params: &[(String, String)],
    allow_nonphysical: bool,
    limit: Option<&SurfaceLimit>,
) -> Result<Scene> {
    let scene = if let Some(b) = builtin::Builtin::from_name(name_or_path) {
        b.build(params)?
    } else {
        if !params.is_empty() {
            return Err(Error::config(
                "--set",
                format!("`--set` sets parameters of built-in scenes ({}); `{name_or_path}` is a scene file, edit it instead", builtin::Builtin::NAMES.join(", ")),
            ));
        }
        file::read_scene_file_within(std::path::Path::new(name_or_path), limit)?
    };
    scene.validate(allow_nonphysical)?;
    Ok(scene)
}

/// Six outward-facing quads of the unit cube [-1,1]³ mapped by the affine
/// 3×4 matrix `m` (rows; last column the translation).
pub fn box_quads(m: [[f64; 4]; 3]) -> [Shape; 6] {
    let map = |p: DVec3| {
        DVec3::new(
            m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + m[0][3],
            m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + m[1][3],
            m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + m[2][3],
        )
    };
    let lin = |p: DVec3| map(p) - map(DVec3::ZERO);
    // Each face: origin corner and two edges with u × v pointing outward
    // in the cube's frame (the map has positive determinant for the boxes
    // we build, so orientation is kept; `box_from_center` checks it).
    let faces: [(DVec3, DVec3, DVec3); 6] = [
        (
            DVec3::new(-1.0, -1.0, 1.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(0.0, 2.0, 0.0),
        ), // +z
        (
            DVec3::new(1.0, -1.0, -1.0),
            DVec3::new(-2.0, 0.0, 0.0),
            DVec3::new(0.0, 2.0, 0.0),
        ), // -z
        (
            DVec3::new(1.0, -1.0, 1.0),
            DVec3::new(0.0, 0.0, -2.0),
            DVec3::new(0.0, 2.0, 0.0),
        ), // +x
        (
            DVec3::new(-1.0, -1.0, -1.0),
            DVec3::new(0.0, 0.0, 2.0),
            DVec3::new(0.0, 2.0, 0.0),
        ), // -x
        (
            DVec3::new(-1.0, 1.0, 1.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(0.0, 0.0, -2.0),
        ), // +y
        (
            DVec3::new(-1.0, -1.0, -1.0),
            DVec3::new(2.0, 0.0, 0.0),
            DVec3::new(0.0, 0.0, 2.0),
        ), // -y
    ];
    faces.map(|(o, u, v)| Shape::Quad {
        origin: map(o),
        u: lin(u),
        v: lin(v),
    })
}

/// The affine map of a box with centre, full size and rotation about +y.
pub fn box_matrix(center: DVec3, size: DVec3, rotate_y_deg: f64) -> [[f64; 4]; 3] {
    let (s, c) = rotate_y_deg.to_radians().sin_cos();
    let h = size * 0.5;
    // R_y · diag(h): x' = c·x + s·z, z' = −s·x + c·z.
    [
        [c * h.x, 0.0, s * h.z, center.x],
        [0.0, h.y, 0.0, center.y],
        [-s * h.x, 0.0, c * h.z, center.z],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn box_quads_face_outward_and_cover_the_cube() {
        let quads = box_quads(box_matrix(
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(2.0, 4.0, 6.0),
            30.0,
        ));
        let center = DVec3::new(1.0, 2.0, 3.0);
        let mut area = 0.0;
        for q in quads {
            let n = q.try_normal().unwrap();
            let c = q.corners().iter().sum::<DVec3>() / 4.0;
            assert!(n.dot(c - center) > 0.0, "face normal points inward");
            area += q.area();
        }
        // 2·(2·4 + 2·6 + 4·6) = 88
        assert!((area - 88.0).abs() < 1e-9, "area {area}");
    }
}
