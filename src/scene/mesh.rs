//! `[[mesh]]` in scene files: Wavefront OBJ meshes as triangles
//! (docs/contract.md "Meshes").
//!
//! Input: an OBJ file (read by the `tobj` crate, positions as f64), a
//! transform and a material mapping; output: one [`Surface`] per triangle,
//! which stage 2 splits at edge midpoints like any `[[triangle]]`
//! (src/patches.rs). Quads and convex n-gons are fanned from their first
//! vertex. The OBJ's counter-clockwise winding gives the front: a face
//! `f a b c` faces the side from which a, b, c run counter-clockwise, so its
//! front normal is (b − a) × (c − a), the right-hand rule of `[[triangle]]`.
//!
//! The file is first scanned line by line (the *pre-scan*) before tobj sees
//! it: faces are counted as they are read, so a mesh too large for the patch
//! budget is refused at the face that crosses it, before anything large is
//! allocated; every face gets its index (the n-th `f` statement, from 1)
//! and line, so every refusal names the file, the face and the fix; vertex
//! indices are range-checked there (tobj only says "out of bounds"); and
//! `l`/`p` statements (polylines, points: not surfaces) are blanked, since
//! tobj would read an `l` with three points as a triangle.
//!
//! `usemtl` names survive without an MTL file: tobj resolves them only
//! through a material library, so the reader hands tobj one synthetic
//! library (first line) holding every `usemtl` name of the pre-scan, and an
//! empty one for each real `mtllib` (an MTL's colours are not the scene's
//! albedos; the scene file's materials are).

use super::Reader;
use crate::scene::{Material, MaterialId, Shape, Surface};
use glam::{DMat3, DVec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use toml::{Table, Value};

/// Keys of a `[[mesh]]` section.
pub const MESH_KEYS: [&str; 8] = [
    "file",
    "material",
    "materials",
    "name",
    "translate",
    "rotate_deg",
    "scale",
    "flip_normals",
];

/// Group name tobj gives faces that precede every `g`/`o` statement.
pub const UNGROUPED: &str = "unnamed_object";

/// The synthetic material library holding the pre-scan's `usemtl` names.
const USEMTL_LIBRARY: &str = "neumann-usemtl-names";

/// One triangle read from an OBJ file, in the file's own coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjTriangle {
    /// Corners, counter-clockwise seen from the front.
    pub vertices: [DVec3; 3],
    /// The face it came from: the n-th `f` statement of the file, from 1.
    pub face: usize,
    /// The line of that `f` statement, from 1.
    pub line: usize,
    /// Its `g`/`o` group ([`UNGROUPED`] before any).
    pub group: String,
    /// Its `usemtl` name, if one is in force.
    pub usemtl: Option<String>,
}

/// An OBJ file's triangles and the names a material mapping may use.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjMesh {
    /// Every triangle, face by face in file order.
    pub triangles: Vec<ObjTriangle>,
    /// Number of faces (`f` statements).
    pub faces: usize,
    /// Group names in order of first appearance.
    pub groups: Vec<String>,
    /// `usemtl` names in order of first appearance.
    pub usemtl: Vec<String>,
}

/// How many triangles the scene can still hold: each triangle becomes at
/// least one patch, and N patches need the dense operator's 8·N² bytes
/// (`Operator::memory_needed`) within 90% of the available memory, as
/// `solve::check_memory` demands later.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleBudget {
    /// Surfaces (so at least patches) the scene has before this mesh.
    pub before: usize,
    /// Memory available for matrices, bytes.
    pub available: u128,
}

impl TriangleBudget {
    /// The budget for this machine (`NEUMANN_MEMORY_LIMIT` or MemAvailable).
    pub fn for_this_machine(before: usize) -> Self {
        TriangleBudget {
            before,
            available: crate::platform::available_memory(),
        }
    }

    /// Most patches the whole scene may have.
    pub fn max_patches(&self) -> usize {
        let n = crate::operator::Operator::max_patches_within(self.available / 10 * 9, 0);
        usize::try_from(n).unwrap_or(usize::MAX)
    }
}

/// Reads an OBJ file (`name` is how messages call it).
pub fn read_obj(path: &Path, name: &str, budget: TriangleBudget) -> Result<ObjMesh, String> {
    let mut text = std::fs::read_to_string(path).map_err(|e| {
        let hint = if e.kind() == std::io::ErrorKind::NotFound {
            "; the path is relative to the scene file's folder"
        } else {
            ""
        };
        format!(
            "cannot read the mesh {name} ({}): {e}{hint}",
            path.display()
        )
    })?;
    parse_obj(&mut text, name, budget)
}

/// What the pre-scan learns of one face.
struct FaceLine {
    line: usize,
}

/// Parses OBJ text; `text` is edited in place (`l`/`p` statements become
/// comments). Messages call the file `name`.
pub fn parse_obj(text: &mut String, name: &str, budget: TriangleBudget) -> Result<ObjMesh, String> {
    let (faces, usemtl) = pre_scan(text, name, budget)?;
    let options = tobj::LoadOptions {
        triangulate: false,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    let library = format!("mtllib {USEMTL_LIBRARY}\n");
    let mut reader =
        std::io::BufReader::new(std::io::Read::chain(library.as_bytes(), text.as_bytes()));
    let (models, _) = tobj::load_obj_buf(&mut reader, &options, |lib| {
        if lib == Path::new(USEMTL_LIBRARY) {
            let mats = usemtl
                .iter()
                .map(|n| tobj::Material {
                    name: n.clone(),
                    ..Default::default()
                })
                .collect();
            let map = usemtl
                .iter()
                .enumerate()
                .map(|(i, n)| (n.clone(), i))
                .collect();
            Ok((mats, map))
        } else {
            Ok((Vec::new(), Default::default()))
        }
    })
    .map_err(|e| diagnose(text, name, e))?;
    // Fan every face into triangles, faces in file order (tobj keeps it:
    // a model ends where the next group or material begins).
    let mut triangles = Vec::new();
    let mut groups: Vec<String> = Vec::new();
    let mut face = 0usize;
    for model in &models {
        if !groups.contains(&model.name) {
            groups.push(model.name.clone());
        }
        let m = &model.mesh;
        let usemtl_name = m.material_id.and_then(|i| usemtl.get(i).cloned());
        let point = |k: u32| {
            let k = k as usize * 3;
            DVec3::new(m.positions[k], m.positions[k + 1], m.positions[k + 2])
        };
        let n_faces = if m.face_arities.is_empty() {
            m.indices.len() / 3
        } else {
            m.face_arities.len()
        };
        let mut start = 0usize;
        for f in 0..n_faces {
            let arity = m.face_arities.get(f).map_or(3, |&a| a as usize);
            let corners: Vec<DVec3> = m.indices[start..start + arity]
                .iter()
                .map(|&k| point(k))
                .collect();
            start += arity;
            let Some(at) = faces.get(face) else {
                return Err(format!("{name}: tobj read more faces than the file's {} `f` statements; please report this file", faces.len()));
            };
            face += 1;
            let here = format!("{name} face {face} (line {})", at.line);
            for vertices in fan(&corners).map_err(|why| format!("{here}: {why}"))? {
                triangles.push(ObjTriangle {
                    vertices,
                    face,
                    line: at.line,
                    group: model.name.clone(),
                    usemtl: usemtl_name.clone(),
                });
            }
        }
    }
    if triangles.is_empty() {
        return Err(format!(
            "{name} has no faces (`f` statements); a mesh needs at least one triangle"
        ));
    }
    Ok(ObjMesh {
        triangles,
        faces: face,
        groups,
        usemtl,
    })
}

/// Counts faces and checks their vertex indices line by line; blanks `l`
/// and `p` statements; collects `usemtl` names (tobj's rule: the rest of
/// the line after the first space, trimmed).
fn pre_scan(
    text: &mut String,
    name: &str,
    budget: TriangleBudget,
) -> Result<(Vec<FaceLine>, Vec<String>), String> {
    let max_patches = budget.max_patches();
    let (mut nv, mut nvt, mut nvn) = (0usize, 0usize, 0usize);
    let mut faces = Vec::new();
    let mut usemtl: Vec<String> = Vec::new();
    let mut triangles = 0usize;
    let mut blank = Vec::new();
    let mut offset = 0usize;
    for (k, raw) in text.split_inclusive('\n').enumerate() {
        let line_no = k + 1;
        let start = offset;
        offset += raw.len();
        let lead = raw.len() - raw.trim_start().len();
        let mut words = raw.split_whitespace();
        match words.next() {
            Some("v") => nv += 1,
            Some("vt") => nvt += 1,
            Some("vn") => nvn += 1,
            Some("l" | "p") => blank.push(start + lead),
            Some("usemtl") => {
                let m = raw.split_once(' ').unwrap_or_default().1.trim();
                if !m.is_empty() && !usemtl.iter().any(|u| u == m) {
                    usemtl.push(m.to_string());
                }
            }
            Some("f") => {
                let face = faces.len() + 1;
                let here = || format!("{name} face {face} (line {line_no})");
                let mut arity = 0usize;
                for token in words {
                    arity += 1;
                    for (part, (count, what)) in token.split('/').zip([
                        (nv, "vertices (`v`)"),
                        (nvt, "texture coordinates (`vt`)"),
                        (nvn, "normals (`vn`)"),
                    ]) {
                        if part.is_empty() {
                            continue;
                        }
                        let i: i64 = part.parse().map_err(|_| {
                            format!("{}: cannot read `{token}` as vertex indices (write v, v/vt, v//vn or v/vt/vn with whole numbers)", here())
                        })?;
                        let ok = if i > 0 {
                            i as usize <= count
                        } else {
                            i != 0 && i.unsigned_abs() as usize <= count
                        };
                        if !ok {
                            return Err(format!("{}: index {i} in `{token}` is out of range: {count} {what} precede this line (OBJ indices count from 1, negative ones back from the latest); fix the index or the face", here()));
                        }
                    }
                }
                if arity < 3 {
                    return Err(format!("{}: a face needs at least 3 vertices, this one has {arity}; remove it (use `l` for a line)", here()));
                }
                triangles += arity - 2;
                let total = budget.before.saturating_add(triangles);
                if total > max_patches {
                    return Err(format!(
                        "{}: the scene has at least {total} surfaces by this face (each triangle is at least one patch), but an operator on more than {max_patches} patches does not fit in {:.1} GiB of memory (8·N² bytes in 90% of it); at most {} triangles of this mesh fit: decimate it",
                        here(),
                        budget.available as f64 / (1u128 << 30) as f64,
                        max_patches.saturating_sub(budget.before)
                    ));
                }
                faces.push(FaceLine { line: line_no });
            }
            _ => {}
        }
    }
    // Polylines and points are not surfaces: make them comments.
    // SAFETY of the edit: `l` and `p` are one ASCII byte, as is `#`.
    let mut bytes = std::mem::take(text).into_bytes();
    for at in blank {
        bytes[at] = b'#';
    }
    *text = String::from_utf8(bytes).map_err(|e| format!("{name}: {e}"))?;
    Ok((faces, usemtl))
}

/// Triangles of one face: itself, or the fan from its first vertex. A
/// face whose area is zero is refused; in a polygon, a fan triangle of
/// zero area (three collinear corners) is dropped, and one turning against
/// the polygon's (Newell) normal means the polygon is not convex.
fn fan(corners: &[DVec3]) -> Result<Vec<[DVec3; 3]>, String> {
    if let Some(p) = corners.iter().find(|p| !p.is_finite()) {
        return Err(format!(
            "a vertex is {p}; coordinates must be finite numbers (no nan or inf)"
        ));
    }
    let scale = corners
        .iter()
        .flat_map(|a| corners.iter().map(move |b| (*a - *b).length()))
        .fold(0.0, f64::max);
    let tiny = |n: DVec3| n.length() <= 2e-12 * scale * scale || n.try_normalize().is_none();
    // Newell's normal: twice the vector area of the polygon.
    let newell: DVec3 = (0..corners.len())
        .map(|k| corners[k].cross(corners[(k + 1) % corners.len()]))
        .sum();
    if tiny(newell) {
        return Err(
            "the face has zero area (its vertices coincide or are collinear); remove it or fix its vertices".into(),
        );
    }
    let mut out = Vec::with_capacity(corners.len() - 2);
    for k in 1..corners.len() - 1 {
        let t = [corners[0], corners[k], corners[k + 1]];
        let n = (t[1] - t[0]).cross(t[2] - t[0]);
        if tiny(n) {
            if corners.len() == 3 {
                return Err("the face has zero area (its vertices are collinear); remove it or fix its vertices".into());
            }
            continue;
        }
        if n.dot(newell) <= 0.0 {
            return Err(format!("the {}-gon cannot be fanned from its first vertex (it is not convex: fan triangle {k} turns the other way); triangulate it in the modeller", corners.len()));
        }
        out.push(t);
    }
    Ok(out)
}

/// tobj's error with the line that caused it, where one can be found.
fn diagnose(text: &str, name: &str, e: tobj::LoadError) -> String {
    let bad_v = text.lines().enumerate().find(|(_, l)| {
        let mut w = l.split_whitespace();
        w.next() == Some("v") && {
            let xyz: Vec<_> = w.take(3).collect();
            xyz.len() < 3 || xyz.iter().any(|x| x.parse::<f64>().is_err())
        }
    });
    match (e, bad_v) {
        (tobj::LoadError::PositionParseError, Some((k, l))) => format!(
            "{name} line {}: cannot read `{}` as a vertex; write `v x y z` with three numbers",
            k + 1,
            l.trim()
        ),
        _ => format!("{name} is not a readable OBJ file: {e} (tobj)"),
    }
}

/// The affine map of a mesh: p ↦ translate + R·(scale ∘ p), with
/// R = R_z(γ)·R_y(β)·R_x(α) for `rotate_deg = [α, β, γ]`: scale first, then
/// rotate about the scene's x axis, then y, then z (fixed axes), then
/// translate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshTransform {
    /// Added last.
    pub translate: DVec3,
    /// Degrees about x, y, z, applied in that order.
    pub rotate_deg: DVec3,
    /// Per-axis factors, none zero (a negative one mirrors).
    pub scale: DVec3,
}

impl Default for MeshTransform {
    fn default() -> Self {
        MeshTransform {
            translate: DVec3::ZERO,
            rotate_deg: DVec3::ZERO,
            scale: DVec3::ONE,
        }
    }
}

impl MeshTransform {
    /// The linear part R·S.
    pub fn linear(&self) -> DMat3 {
        let r = self.rotate_deg;
        DMat3::from_rotation_z(r.z.to_radians())
            * DMat3::from_rotation_y(r.y.to_radians())
            * DMat3::from_rotation_x(r.x.to_radians())
            * DMat3::from_diagonal(self.scale)
    }

    /// True when the map mirrors (an odd number of negative scales): the
    /// winding is then reversed so the front stays the mapped front.
    pub fn mirrors(&self) -> bool {
        self.scale.x * self.scale.y * self.scale.z < 0.0
    }
}

impl Reader<'_> {
    /// `[[mesh]]` sections: one surface per triangle. `before` is the
    /// number of surfaces the file already has (the patch budget counts
    /// them too).
    pub(super) fn meshes(
        &self,
        t: &Table,
        materials: &[Material],
        before: usize,
    ) -> crate::error::Result<Vec<Surface>> {
        let mut surfaces = Vec::new();
        let available = crate::platform::available_memory();
        for (k, m) in self.array_of_tables(t, "mesh")?.iter().enumerate() {
            let at = format!("mesh[{k}]");
            self.check_keys(m, &MESH_KEYS, &at)?;
            let file = self.opt_str(m, "file", &at)?.ok_or_else(|| {
                self.err(
                    format!("{at}.file"),
                    "missing; give the OBJ file's path, relative to the scene file",
                )
            })?;
            let default = m
                .contains_key("material")
                .then(|| self.material_ref(m, &at, materials))
                .transpose()?;
            let transform = self.mesh_transform(m, &at)?;
            let flip = match m.get("flip_normals") {
                None => false,
                Some(v) => v.as_bool().ok_or_else(|| {
                    self.err(format!("{at}.flip_normals"), "must be true or false")
                })?,
            };
            let dir = Path::new(self.file).parent().unwrap_or(Path::new("."));
            let path: PathBuf = dir.join(&file);
            let budget = TriangleBudget {
                before: before + surfaces.len(),
                available,
            };
            let mesh = read_obj(&path, &file, budget)
                .map_err(|why| self.err(format!("{at}.file"), why))?;
            let mapping = self.mesh_materials(m, &at, materials, &mesh, &file)?;
            let stem = Path::new(&file)
                .file_stem()
                .map_or("mesh".into(), |s| s.to_string_lossy().into_owned());
            let name = self.opt_str(m, "name", &at)?.unwrap_or(stem);
            let lin = transform.linear();
            let reverse = transform.mirrors() != flip;
            for tri in &mesh.triangles {
                let here = format!("{file} face {} (line {})", tri.face, tri.line);
                let material = tri
                    .usemtl
                    .as_ref()
                    .and_then(|u| mapping.get(u.as_str()))
                    .or_else(|| mapping.get(tri.group.as_str()))
                    .copied()
                    .or(default)
                    .ok_or_else(|| {
                        let usemtl = tri
                            .usemtl
                            .as_ref()
                            .map_or(String::new(), |u| format!(", usemtl `{u}`"));
                        self.err(
                            format!("{at}.material"),
                            format!("{here} (group `{}`{usemtl}) has no material: add `material = \"...\"` for every unmapped face, or map its group or usemtl name in `materials`", tri.group),
                        )
                    })?;
                let mut v = tri.vertices.map(|p| transform.translate + lin * p);
                if reverse {
                    v.swap(1, 2);
                }
                let shape = Shape::Triangle { vertices: v };
                let group = if tri.group == UNGROUPED {
                    String::new()
                } else {
                    format!("{}/", tri.group)
                };
                let surface = self
                    .checked_surface(format!("{name}/{group}f{}", tri.face), shape, material, &at)
                    .map_err(|e| match e {
                        crate::Error::Scene { reason, .. } => self.err(
                            format!("{at}.file"),
                            format!("{here}, after the transform: {reason}; check `scale` and `translate`"),
                        ),
                        e => e,
                    })?;
                surfaces.push(surface);
            }
        }
        Ok(surfaces)
    }

    /// `translate`, `rotate_deg`, `scale` (a number or [x, y, z]).
    fn mesh_transform(&self, m: &Table, at: &str) -> crate::error::Result<MeshTransform> {
        let d = MeshTransform::default();
        let scale = match m.get("scale") {
            None => d.scale,
            Some(v @ Value::Array(_)) => self.vec3_value(v, &format!("{at}.scale"))?.into(),
            Some(v) => DVec3::splat(self.number(v, &format!("{at}.scale"))?),
        };
        if scale.cmpeq(DVec3::ZERO).any() {
            return Err(self.err(
                format!("{at}.scale"),
                format!("{scale} has a zero factor, which flattens the mesh; every factor must be non-zero (negative mirrors)"),
            ));
        }
        Ok(MeshTransform {
            translate: self
                .opt_vec3(m, "translate", at)?
                .map_or(d.translate, DVec3::from),
            rotate_deg: self
                .opt_vec3(m, "rotate_deg", at)?
                .map_or(d.rotate_deg, DVec3::from),
            scale,
        })
    }

    /// `materials = { NAME = "material", ... }`: OBJ group or `usemtl`
    /// names to scene materials; a key the file does not use is refused
    /// (a typo would silently fall back to `material`).
    fn mesh_materials<'m>(
        &self,
        m: &Table,
        at: &str,
        materials: &[Material],
        mesh: &'m ObjMesh,
        file: &str,
    ) -> crate::error::Result<HashMap<&'m str, MaterialId>> {
        let mut out = HashMap::new();
        let Some(v) = m.get("materials") else {
            return Ok(out);
        };
        let field = format!("{at}.materials");
        let table = v.as_table().ok_or_else(|| {
            self.err(
                &field,
                "must be a table of OBJ names to materials, e.g. materials = { floor = \"white\" }",
            )
        })?;
        let names: Vec<&str> = mesh
            .usemtl
            .iter()
            .chain(&mesh.groups)
            .map(String::as_str)
            .collect();
        for (key, value) in table {
            let Some(&known) = names.iter().find(|n| **n == key.as_str()) else {
                let hint = match crate::error::nearest(key, &names) {
                    Some(s) => format!("did you mean `{s}`? "),
                    None => String::new(),
                };
                return Err(self.err(
                    format!("{field}.{key}"),
                    format!(
                        "{file} has no group (`g`/`o`) or `usemtl` named `{key}`; {hint}its groups: {}; its usemtl names: {}",
                        list(&mesh.groups),
                        list(&mesh.usemtl)
                    ),
                ));
            };
            let material = value.as_str().ok_or_else(|| {
                self.err(
                    format!("{field}.{key}"),
                    "must be a string naming a material",
                )
            })?;
            let id = self.material_named(material, &format!("{field}.{key}"), materials)?;
            out.insert(known, id);
        }
        Ok(out)
    }
}

fn list(names: &[String]) -> String {
    if names.is_empty() {
        "(none)".into()
    } else {
        names
            .iter()
            .map(|n| format!("`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROOMY: TriangleBudget = TriangleBudget {
        before: 0,
        available: 1 << 40,
    };

    fn parse(text: &str) -> Result<ObjMesh, String> {
        parse_obj(&mut text.to_string(), "t.obj", ROOMY)
    }

    #[test]
    fn quad_is_fanned_counter_clockwise_with_groups_and_usemtl() {
        let m = parse(
            "mtllib absent.mtl\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\ng floor\nusemtl red\nf 1 2 3 4\ng wall\nf -4 -2 -1\nl 1 2 3\n",
        )
        .unwrap();
        assert_eq!(m.faces, 2);
        assert_eq!(m.triangles.len(), 3, "{:?}", m.triangles);
        assert_eq!(m.groups, ["floor", "wall"]);
        assert_eq!(m.usemtl, ["red"]);
        let t = &m.triangles[1];
        // An absent MTL file is not read; `l` is no face.
        assert_eq!((t.face, t.line, t.group.as_str()), (1, 8, "floor"));
        assert_eq!(t.usemtl.as_deref(), Some("red"));
        assert_eq!(
            t.vertices,
            [DVec3::ZERO, DVec3::new(1.0, 1.0, 0.0), DVec3::Y]
        );
        let n = (t.vertices[1] - t.vertices[0]).cross(t.vertices[2] - t.vertices[0]);
        assert!(n.z > 0.0, "counter-clockwise seen from +z faces +z");
        // Negative indices count back from the latest vertex: 1, 3, 4.
        assert_eq!(m.triangles[2].vertices[1], DVec3::new(1.0, 1.0, 0.0));
        assert_eq!(m.triangles[2].group, "wall");
    }

    #[test]
    fn bad_faces_name_the_face_and_line() {
        let e = parse("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 0 1 0\nf 1 2 4\nf 1 2 3\n").unwrap_err();
        assert!(
            e.contains("t.obj face 2 (line 6)") && e.contains("zero area"),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0 0\nf 1 2 3\n").unwrap_err();
        assert!(
            e.contains("face 1 (line 3)") && e.contains("index 3") && e.contains("2 vertices"),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n").unwrap_err();
        assert!(e.contains("face 1 (line 4)") && e.contains("finite"), "{e}");
        let e = parse("v 0 0 0\nv 1 0 0\nv 0 x 0\nf 1 2 3\n").unwrap_err();
        assert!(e.contains("line 3") && e.contains("v 0 x 0"), "{e}");
        let e = parse("v 0 0 0\nv 1 0 0\nf 1 2\n").unwrap_err();
        assert!(
            e.contains("face 1 (line 3)") && e.contains("at least 3"),
            "{e}"
        );
        let e = parse("v 0 0 0\nv 2 1 0\nv 0 2 0\nv 1 1 0\nf 1 2 3 4\n").unwrap_err();
        assert!(e.contains("not convex"), "{e}");
        let e = parse("v 0 0 0\n").unwrap_err();
        assert!(e.contains("no faces"), "{e}");
    }

    #[test]
    fn budget_refuses_at_the_face_that_crosses_it() {
        // 90% of 8·10² bytes allows 8·N² ≤ 720: N = 9 patches; 7 surfaces
        // before the mesh leave room for 2 triangles, the third is refused.
        let budget = TriangleBudget {
            before: 7,
            available: 800,
        };
        assert_eq!(budget.max_patches(), 9);
        let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 3\nf 1 2 3\nf 1 2 3\n";
        let e = parse_obj(&mut text.to_string(), "t.obj", budget).unwrap_err();
        assert!(
            e.contains("face 3 (line 6)") && e.contains("at most 2 triangles"),
            "{e}"
        );
    }

    #[test]
    fn transform_scales_then_rotates_x_y_z_then_translates() {
        let t = MeshTransform {
            translate: DVec3::new(1.0, 2.0, 3.0),
            rotate_deg: DVec3::new(90.0, 90.0, 0.0),
            scale: DVec3::new(2.0, 1.0, 1.0),
        };
        // x̂ → scale 2x̂ → R_x keeps it → R_y(90°) sends x to −z.
        let p = t.translate + t.linear() * DVec3::X;
        assert!((p - DVec3::new(1.0, 2.0, 1.0)).length() < 1e-12, "{p}");
        // ŷ → R_x(90°) → ẑ → R_y(90°) → x̂.
        let q = t.linear() * DVec3::Y;
        assert!((q - DVec3::X).length() < 1e-12, "{q}");
        assert!(!t.mirrors());
        assert!(MeshTransform {
            scale: DVec3::new(-1.0, 1.0, 1.0),
            ..t
        }
        .mirrors());
    }
}
