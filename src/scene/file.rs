//! Scene files (TOML, docs/contract.md "Scene files"): parsing and checking.
//!
//! The file is parsed into a TOML table and walked by hand so that every
//! message names the file, the field (`quad[2].origin`) and what would be
//! valid, unknown keys get the nearest valid key suggested, and no input can
//! panic. A file states only what differs from the defaults.

use super::{
    box_matrix, box_quads, Camera, Material, MaterialId, Scene, Shape, Surface, MAX_COORDINATE,
    MAX_EMISSION,
};
use crate::bsdf::Bsdf;
use crate::environment::{EnvMap, Environment};
use crate::error::{nearest, Error, Result};
use crate::radiance::Rgb;
use glam::DVec3;
use std::path::Path;
use toml::{Table, Value};

// A child of the reader, so that `[[mesh]]` walks its tables with the
// reader's own helpers; the file lives beside this one.
#[path = "mesh.rs"]
pub mod mesh;

/// Reads and checks a scene file (not yet [`Scene::validate`]d).
pub fn read_scene_file(path: &Path) -> Result<Scene> {
    read_scene_file_within(path, None)
}

/// Surfaces declared by `[[quad]]`, `[[triangle]]` and `[[box]]` headers
/// (a box is six), counted in the text before it is parsed: a file with
/// far too many is refused in milliseconds, not after seconds of parsing
/// and gigabytes of TOML tables. Inline arrays of tables are not seen here;
/// the count after parsing catches them.
pub fn count_declared_surfaces(text: &str) -> [usize; 3] {
    let mut n = [0usize; 3];
    for line in text.lines() {
        match line.trim_start() {
            l if l.starts_with("[[quad]]") => n[0] += 1,
            l if l.starts_with("[[triangle]]") => n[1] += 1,
            l if l.starts_with("[[box]]") => n[2] += 1,
            _ => {}
        }
    }
    n
}

/// [`read_scene_file`] refusing, before and after parsing, a file with more
/// surfaces than `limit` allows.
pub fn read_scene_file_within(path: &Path, limit: Option<&super::SurfaceLimit>) -> Result<Scene> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        let hint = if e.kind() == std::io::ErrorKind::NotFound {
            let names = super::builtin::Builtin::NAMES;
            let guess = match nearest(&path.display().to_string(), &names) {
                Some(n) => format!("; did you mean `{n}`?"),
                None => String::new(),
            };
            format!(
                " (not a file, and not a built-in scene: {}{guess})",
                names.join(", ")
            )
        } else {
            String::new()
        };
        Error::Scene {
            file: path.display().to_string(),
            field: "(file)".into(),
            reason: format!("cannot read the scene file: {e}{hint}"),
        }
    })?;
    let file = path.display().to_string();
    if let Some(limit) = limit {
        let [q, t, b] = count_declared_surfaces(&text);
        limit.check(
            &file,
            q + t + 6 * b,
            &format!(" ({q} [[quad]], {t} [[triangle]], {b} [[box]] of six faces)"),
        )?;
    }
    let scene = parse_scene(&text, &file)?;
    if let Some(limit) = limit {
        limit.check(&file, scene.surfaces.len(), "")?;
    }
    Ok(scene)
}

/// Parses scene TOML text; `file` names it in messages.
pub fn parse_scene(text: &str, file: &str) -> Result<Scene> {
    let table: Table = text.parse().map_err(|e: toml::de::Error| Error::Scene {
        file: file.into(),
        field: "(syntax)".into(),
        reason: syntax_message(text, &e),
    })?;
    Reader { file }.scene(&table)
}

/// The toml crate's message with the line and column spelled out.
fn syntax_message(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().to_string();
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("TOML syntax error at line {line}, column {col}: {msg}")
        }
        None => format!("TOML syntax error: {msg}"),
    }
}

const TOP_KEYS: [&str; 8] = [
    "materials",
    "quad",
    "triangle",
    "box",
    "mesh",
    "camera",
    "point_light",
    "environment",
];
const ENVIRONMENT_KEYS: [&str; 3] = ["radiance", "map", "scale"];
const POINT_LIGHT_KEYS: [&str; 2] = ["position", "intensity"];
const MATERIAL_KEYS: [&str; 2] = ["albedo", "emission"];
const QUAD_KEYS: [&str; 5] = ["material", "origin", "u", "v", "name"];
const TRIANGLE_KEYS: [&str; 3] = ["material", "vertices", "name"];
const BOX_KEYS: [&str; 5] = ["material", "center", "size", "rotate_y_deg", "name"];
const CAMERA_KEYS: [&str; 5] = ["eye", "look_at", "up", "fov_deg", "resolution"];

/// Why a coordinate is refused (docs/contract.md "Ranges").
pub const COORDINATE_RANGE: &str = "coordinates and sizes must lie within ±1e15 scene units (geometry is traced in f32, whose squared lengths and areas must stay finite; docs/contract.md \"Ranges\"); rescale the scene";
/// Why an emission is refused (docs/contract.md "Ranges").
pub const EMISSION_RANGE: &str = "emission, intensity and sky radiance must be at most 1e20 per channel (images are f32: radiance up to 1e20/(1 − ρ) and its sums must stay finite; docs/contract.md \"Ranges\"); scale every light down by the same factor, which scales the result alike";

struct Reader<'a> {
    file: &'a str,
}

impl Reader<'_> {
    fn err(&self, field: impl Into<String>, reason: impl Into<String>) -> Error {
        Error::Scene {
            file: self.file.into(),
            field: field.into(),
            reason: reason.into(),
        }
    }

    fn check_keys(&self, t: &Table, valid: &[&str], at: &str) -> Result<()> {
        for key in t.keys() {
            if !valid.contains(&key.as_str()) {
                let field = if at.is_empty() {
                    key.clone()
                } else {
                    format!("{at}.{key}")
                };
                let hint = match nearest(key, valid) {
                    Some(s) => format!("did you mean `{s}`? "),
                    None => String::new(),
                };
                return Err(self.err(
                    field,
                    format!(
                        "unknown key; {hint}valid keys here are {}",
                        valid.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    fn scene(&self, t: &Table) -> Result<Scene> {
        self.check_keys(t, &TOP_KEYS, "")?;
        let materials = self.materials(t)?;
        let mut surfaces = self.quads(t, &materials)?;
        surfaces.extend(self.triangles(t, &materials)?);
        surfaces.extend(self.boxes(t, &materials)?);
        surfaces.extend(self.meshes(t, &materials, surfaces.len())?);
        if surfaces.is_empty() {
            return Err(self.err(
                "(file)",
                "the scene has no surfaces; add at least one [[quad]], [[triangle]], [[box]] or [[mesh]]",
            ));
        }
        Ok(Scene {
            source: self.file.into(),
            materials,
            surfaces,
            camera: t.get("camera").map(|v| self.camera(v)).transpose()?,
            point_lights: self.point_lights(t)?,
            environment: t
                .get("environment")
                .map(|v| self.environment(v))
                .transpose()?,
        })
    }

    /// `[materials.NAME]`, sorted by name for a stable order (toml keeps
    /// file order only with a feature).
    fn materials(&self, t: &Table) -> Result<Vec<Material>> {
        let mut materials = Vec::new();
        let Some(v) = t.get("materials") else {
            return Ok(materials);
        };
        let mt = v
            .as_table()
            .ok_or_else(|| self.err("materials", "must be a table of [materials.NAME] sections"))?;
        let mut names: Vec<&String> = mt.keys().collect();
        names.sort();
        for name in names {
            let at = format!("materials.{name}");
            let m = mt[name]
                .as_table()
                .ok_or_else(|| self.err(&at, "must be a table with albedo and/or emission"))?;
            let emission = self.opt_vec3(m, "emission", &at)?.unwrap_or([0.0; 3]);
            self.emission(emission, &format!("{at}.emission"))?;
            let emission: Rgb = emission.into();
            if !m.contains_key("bsdf") {
                self.check_keys(m, &MATERIAL_KEYS, &at)?;
                materials.push(Material {
                    name: name.clone(),
                    albedo: self.opt_vec3(m, "albedo", &at)?.unwrap_or([0.5; 3]).into(),
                    emission,
                    bsdf: None,
                });
                continue;
            }
            // A Mitsuba 3 plugin: its parameters, names and defaults
            // (crate::bsdf); `diffuse` is the operator's own material.
            let bsdf = Bsdf::from_params(name, m).map_err(|e| {
                // "materials.NAME.FIELD: reason" → the field and the reason.
                let (field, reason) = e.split_once(": ").unwrap_or((at.as_str(), e.as_str()));
                self.err(field, reason)
            })?;
            materials.push(match bsdf {
                Bsdf::Diffuse(d) => Material {
                    name: name.clone(),
                    albedo: d.reflectance,
                    emission,
                    bsdf: None,
                },
                b => Material {
                    name: name.clone(),
                    albedo: b.albedo_hint(),
                    emission,
                    bsdf: Some(b),
                },
            });
        }
        Ok(materials)
    }

    fn quads(&self, t: &Table, materials: &[Material]) -> Result<Vec<Surface>> {
        let mut surfaces = Vec::new();
        for (k, q) in self.array_of_tables(t, "quad")?.iter().enumerate() {
            let at = format!("quad[{k}]");
            self.check_keys(q, &QUAD_KEYS, &at)?;
            let material = self.material_ref(q, &at, materials)?;
            let shape = Shape::Quad {
                origin: self.req_coord(q, "origin", &at)?.into(),
                u: self.req_coord(q, "u", &at)?.into(),
                v: self.req_coord(q, "v", &at)?.into(),
            };
            let name = self.opt_str(q, "name", &at)?.unwrap_or_else(|| at.clone());
            surfaces.push(self.checked_surface(name, shape, material, &at)?);
        }
        Ok(surfaces)
    }

    fn triangles(&self, t: &Table, materials: &[Material]) -> Result<Vec<Surface>> {
        let mut surfaces = Vec::new();
        for (k, tri) in self.array_of_tables(t, "triangle")?.iter().enumerate() {
            let at = format!("triangle[{k}]");
            self.check_keys(tri, &TRIANGLE_KEYS, &at)?;
            let material = self.material_ref(tri, &at, materials)?;
            let field = format!("{at}.vertices");
            let verts = tri
                .get("vertices")
                .ok_or_else(|| {
                    self.err(
                        &field,
                        "missing; give three points [[x,y,z],[x,y,z],[x,y,z]]",
                    )
                })?
                .as_array()
                .filter(|a| a.len() == 3)
                .ok_or_else(|| {
                    self.err(&field, "must be a list of exactly three points [x,y,z]")
                })?;
            let mut v = [DVec3::ZERO; 3];
            for (i, p) in verts.iter().enumerate() {
                let f = format!("{field}[{i}]");
                v[i] = self.coord(self.vec3_value(p, &f)?, &f)?.into();
            }
            let name = self
                .opt_str(tri, "name", &at)?
                .unwrap_or_else(|| at.clone());
            let shape = Shape::Triangle { vertices: v };
            surfaces.push(self.checked_surface(name, shape, material, &at)?);
        }
        Ok(surfaces)
    }

    /// `[[box]]`: six outward-facing quads.
    fn boxes(&self, t: &Table, materials: &[Material]) -> Result<Vec<Surface>> {
        let mut surfaces = Vec::new();
        for (k, b) in self.array_of_tables(t, "box")?.iter().enumerate() {
            let at = format!("box[{k}]");
            self.check_keys(b, &BOX_KEYS, &at)?;
            let material = self.material_ref(b, &at, materials)?;
            let center: DVec3 = self.opt_coord(b, "center", &at)?.unwrap_or([0.0; 3]).into();
            let size: DVec3 = self.opt_coord(b, "size", &at)?.unwrap_or([1.0; 3]).into();
            if size.min_element() <= 0.0 {
                return Err(self.err(
                    format!("{at}.size"),
                    format!("{size} has a component ≤ 0; every side length must be positive"),
                ));
            }
            let rot = self.opt_f64(b, "rotate_y_deg", &at)?.unwrap_or(0.0);
            let name = self.opt_str(b, "name", &at)?.unwrap_or_else(|| at.clone());
            const FACES: [&str; 6] = ["front", "back", "right", "left", "top", "bottom"];
            for (face, shape) in FACES.iter().zip(box_quads(box_matrix(center, size, rot))) {
                let face_name = format!("{name}_{face}");
                surfaces.push(self.checked_surface(face_name, shape, material, &at)?);
            }
        }
        Ok(surfaces)
    }

    fn point_lights(&self, t: &Table) -> Result<Vec<super::PointLight>> {
        let mut point_lights = Vec::new();
        for (k, l) in self.array_of_tables(t, "point_light")?.iter().enumerate() {
            let at = format!("point_light[{k}]");
            self.check_keys(l, &POINT_LIGHT_KEYS, &at)?;
            let intensity = self.req_vec3(l, "intensity", &at)?;
            self.emission(intensity, &format!("{at}.intensity"))?;
            if intensity.iter().any(|x| *x < 0.0) {
                return Err(self.err(
                    format!("{at}.intensity"),
                    "every channel must be ≥ 0 (W/sr)",
                ));
            }
            point_lights.push(super::PointLight {
                position: self.req_coord(l, "position", &at)?.into(),
                intensity: intensity.into(),
            });
        }
        Ok(point_lights)
    }

    /// `[environment]`: a constant `radiance`, or a lat-long EXR `map`
    /// (relative to the scene file) times `scale` (default 1).
    fn environment(&self, v: &Value) -> Result<Environment> {
        let at = "environment";
        let e = v
            .as_table()
            .ok_or_else(|| self.err(at, "must be a table: [environment] with radiance or map"))?;
        self.check_keys(e, &ENVIRONMENT_KEYS, at)?;
        let radiance = self.opt_vec3(e, "radiance", at)?;
        let map = self.opt_str(e, "map", at)?;
        let scale = self.opt_f64(e, "scale", at)?;
        match (radiance, map) {
            (Some(_), Some(_)) => Err(self.err(
                at,
                "give either `radiance` (a constant sky) or `map` (an EXR), not both",
            )),
            (None, None) => Err(self.err(
                at,
                "needs `radiance = [r, g, b]` (a constant sky) or `map = \"sky.exr\"`",
            )),
            (Some(r), None) => {
                if scale.is_some() {
                    return Err(self.err(
                        "environment.scale",
                        "applies to a `map` only; scale the `radiance` itself",
                    ));
                }
                if r.iter().any(|x| *x < 0.0) {
                    return Err(self.err("environment.radiance", "every channel must be ≥ 0"));
                }
                self.emission(r, "environment.radiance")?;
                Ok(Environment::Constant { radiance: r.into() })
            }
            (None, Some(m)) => {
                if let Some(k) = scale {
                    if !(0.0..=MAX_EMISSION).contains(&k) {
                        return Err(self.err(
                            "environment.scale",
                            format!("{k} is outside [0, {MAX_EMISSION:e}]: {EMISSION_RANGE}"),
                        ));
                    }
                }
                let dir = Path::new(self.file).parent().unwrap_or(Path::new("."));
                let path = dir.join(&m);
                let map = EnvMap::load(&path, scale.unwrap_or(1.0))
                    .map_err(|reason| self.err("environment.map", reason))?;
                Ok(Environment::Map(map))
            }
        }
    }

    fn checked_surface(
        &self,
        name: String,
        shape: Shape,
        material: MaterialId,
        at: &str,
    ) -> Result<Surface> {
        for p in shape.corners() {
            if !p.is_finite() || p.abs().max_element() > MAX_COORDINATE {
                return Err(self.err(at, format!("a corner is at {p}: {COORDINATE_RANGE}")));
            }
        }
        let scale = shape.max_edge();
        if shape.try_normal().is_none() || shape.area() <= 1e-12 * scale * scale {
            let why = match shape {
                Shape::Quad { .. } => "zero-area quad: u and v must be non-zero and not parallel",
                Shape::Triangle { .. } => {
                    "degenerate triangle: its three vertices are collinear or coincide"
                }
            };
            return Err(self.err(at, why));
        }
        Ok(Surface {
            name,
            shape,
            material,
        })
    }

    fn camera(&self, v: &Value) -> Result<Camera> {
        let c = v
            .as_table()
            .ok_or_else(|| self.err("camera", "must be a [camera] table"))?;
        self.check_keys(c, &CAMERA_KEYS, "camera")?;
        let d = Camera::default();
        let resolution = match c.get("resolution") {
            None => d.resolution,
            Some(r) => {
                let a = r.as_array().filter(|a| a.len() == 2);
                let wh: Option<Vec<u32>> = a.and_then(|a| {
                    a.iter()
                        .map(|x| x.as_integer().and_then(|i| u32::try_from(i).ok()))
                        .collect()
                });
                match wh {
                    Some(wh) => [wh[0], wh[1]],
                    None => {
                        return Err(self.err(
                            "camera.resolution",
                            "must be [width, height], two positive integers",
                        ))
                    }
                }
            }
        };
        Ok(Camera {
            eye: self
                .opt_coord(c, "eye", "camera")?
                .map_or(d.eye, DVec3::from),
            look_at: self
                .opt_coord(c, "look_at", "camera")?
                .map_or(d.look_at, DVec3::from),
            up: self.opt_coord(c, "up", "camera")?.map_or(d.up, DVec3::from),
            fov_deg: self.opt_f64(c, "fov_deg", "camera")?.unwrap_or(d.fov_deg),
            resolution,
        })
    }

    fn array_of_tables<'t>(&self, t: &'t Table, key: &str) -> Result<Vec<&'t Table>> {
        match t.get(key) {
            None => Ok(Vec::new()),
            Some(Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(k, v)| {
                    v.as_table().ok_or_else(|| {
                        self.err(
                            format!("{key}[{k}]"),
                            format!("must be a table; write [[{key}]] sections"),
                        )
                    })
                })
                .collect(),
            Some(_) => Err(self.err(
                key,
                format!("must be an array of tables; write [[{key}]] sections"),
            )),
        }
    }

    fn material_ref(&self, t: &Table, at: &str, materials: &[Material]) -> Result<MaterialId> {
        let field = format!("{at}.material");
        let name = t
            .get("material")
            .ok_or_else(|| self.err(&field, "missing; name one of the [materials.NAME] sections"))?
            .as_str()
            .ok_or_else(|| self.err(&field, "must be a string naming a material"))?;
        self.material_named(name, &field, materials)
    }

    /// The material called `name`; `field` is where the name was given.
    fn material_named(
        &self,
        name: &str,
        field: &str,
        materials: &[Material],
    ) -> Result<MaterialId> {
        match materials.iter().position(|m| m.name == name) {
            Some(i) => Ok(MaterialId(i as u32)),
            None => {
                let names: Vec<&str> = materials.iter().map(|m| m.name.as_str()).collect();
                let hint = match nearest(name, &names) {
                    Some(s) => format!("did you mean `{s}`? "),
                    None => String::new(),
                };
                let defined = if names.is_empty() {
                    "no materials are defined; add a [materials.NAME] section".to_string()
                } else {
                    format!("defined materials: {}", names.join(", "))
                };
                Err(self.err(field, format!("unknown material `{name}`; {hint}{defined}")))
            }
        }
    }

    fn number(&self, v: &Value, field: &str) -> Result<f64> {
        let x = match v {
            Value::Float(f) => *f,
            Value::Integer(i) => *i as f64,
            _ => return Err(self.err(field, format!("expected a number, found {}", v.type_str()))),
        };
        if !x.is_finite() {
            return Err(self.err(field, format!("{x} is not a finite number")));
        }
        Ok(x)
    }

    fn vec3_value(&self, v: &Value, field: &str) -> Result<[f64; 3]> {
        let a = v
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or_else(|| self.err(field, "expected a list of three numbers [x, y, z]"))?;
        let mut out = [0.0; 3];
        for (i, x) in a.iter().enumerate() {
            out[i] = self.number(x, &format!("{field}[{i}]"))?;
        }
        Ok(out)
    }

    fn opt_vec3(&self, t: &Table, key: &str, at: &str) -> Result<Option<[f64; 3]>> {
        t.get(key)
            .map(|v| self.vec3_value(v, &format!("{at}.{key}")))
            .transpose()
    }

    fn req_vec3(&self, t: &Table, key: &str, at: &str) -> Result<[f64; 3]> {
        self.opt_vec3(t, key, at)?.ok_or_else(|| {
            self.err(
                format!("{at}.{key}"),
                "missing; give a list of three numbers [x, y, z]",
            )
        })
    }

    /// A point or a length, within ±[`MAX_COORDINATE`].
    fn coord(&self, v: [f64; 3], field: &str) -> Result<[f64; 3]> {
        for (i, x) in v.iter().enumerate() {
            if x.abs() > MAX_COORDINATE {
                return Err(self.err(
                    format!("{field}[{i}]"),
                    format!("{x:e}: {COORDINATE_RANGE}"),
                ));
            }
        }
        Ok(v)
    }

    fn opt_coord(&self, t: &Table, key: &str, at: &str) -> Result<Option<[f64; 3]>> {
        self.opt_vec3(t, key, at)?
            .map(|v| self.coord(v, &format!("{at}.{key}")))
            .transpose()
    }

    fn req_coord(&self, t: &Table, key: &str, at: &str) -> Result<[f64; 3]> {
        let v = self.req_vec3(t, key, at)?;
        self.coord(v, &format!("{at}.{key}"))
    }

    /// Emitted radiance or intensity, at most [`MAX_EMISSION`] per channel.
    fn emission(&self, v: [f64; 3], field: &str) -> Result<()> {
        for (i, x) in v.iter().enumerate() {
            if *x > MAX_EMISSION {
                return Err(self.err(format!("{field}[{i}]"), format!("{x:e}: {EMISSION_RANGE}")));
            }
        }
        Ok(())
    }

    fn opt_f64(&self, t: &Table, key: &str, at: &str) -> Result<Option<f64>> {
        t.get(key)
            .map(|v| self.number(v, &format!("{at}.{key}")))
            .transpose()
    }

    fn opt_str(&self, t: &Table, key: &str, at: &str) -> Result<Option<String>> {
        t.get(key)
            .map(|v| {
                v.as_str()
                    .map(str::to_string)
                    .ok_or_else(|| self.err(format!("{at}.{key}"), "must be a string"))
            })
            .transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radiance::Rgb;

    const GOOD: &str = r#"
[materials.white]
albedo = [0.8, 0.8, 0.8]
[materials.lamp]
emission = [1, 1, 1]
[[quad]]
material = "white"
origin = [-1.0, -1.0, 1.0]
u = [2.0, 0.0, 0.0]
v = [0.0, 0.0, -2.0]
name = "floor"
[[triangle]]
material = "lamp"
vertices = [[0,0,0], [1,0,0], [0,1,0]]
[[box]]
material = "white"
size = [0.5, 0.5, 0.5]
"#;

    #[test]
    fn good_file_parses_with_defaults() {
        let s = parse_scene(GOOD, "good.toml").unwrap();
        assert_eq!(s.surfaces.len(), 1 + 1 + 6);
        assert_eq!(s.surfaces[0].name, "floor");
        let lamp = &s.materials[s.surfaces[1].material.0 as usize];
        assert_eq!(lamp.albedo, Rgb([0.5; 3]));
        assert_eq!(lamp.emission, Rgb([1.0; 3]));
        assert!(s.camera.is_none());
        let n = s.surfaces[0].shape.try_normal().unwrap();
        assert!((n - DVec3::Y).length() < 1e-12, "front of the floor is +y");
    }

    #[test]
    fn unknown_key_suggests_the_nearest() {
        let e = parse_scene(&GOOD.replace("origin =", "orign ="), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("quad[0].orign") && e.contains("did you mean `origin`"),
            "{e}"
        );
    }

    #[test]
    fn syntax_error_names_line_and_column() {
        let e = parse_scene("[[quad]]\norigin = [1, 2,\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("f.toml") && e.contains("line "), "{e}");
    }

    #[test]
    fn unknown_material_lists_defined_ones() {
        let e = parse_scene(&GOOD.replace("\"lamp\"\nvert", "\"lmap\"\nvert"), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("triangle[0].material") && e.contains("did you mean `lamp`"),
            "{e}"
        );
    }

    #[test]
    fn degenerate_shapes_are_refused() {
        let e = parse_scene(
            &GOOD.replace("v = [0.0, 0.0, -2.0]", "v = [4.0, 0.0, 0.0]"),
            "f.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("zero-area quad"), "{e}");
        let e = parse_scene(
            &GOOD.replace("[[0,0,0], [1,0,0], [0,1,0]]", "[[0,0,0], [1,0,0], [2,0,0]]"),
            "f.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("degenerate triangle"), "{e}");
    }

    #[test]
    fn point_lights_parse_and_negative_intensity_is_refused() {
        let text =
            format!("{GOOD}\n[[point_light]]\nposition = [0, 0.5, 0]\nintensity = [1, 2, 3]\n");
        let s = parse_scene(&text, "f.toml").unwrap();
        assert_eq!(s.point_lights.len(), 1);
        assert_eq!(s.point_lights[0].intensity, Rgb([1.0, 2.0, 3.0]));
        let e = parse_scene(&text.replace("[1, 2, 3]", "[1, -2, 3]"), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("point_light[0].intensity"), "{e}");
        let e = parse_scene(&text.replace("position =", "postion ="), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("did you mean `position`"), "{e}");
    }

    #[test]
    fn nan_is_refused() {
        let e = parse_scene(&GOOD.replace("origin = [-1.0,", "origin = [nan,"), "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("quad[0].origin[0]") && e.contains("finite"),
            "{e}"
        );
    }
}
