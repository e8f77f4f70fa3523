//! The canonical scenes that tests, experiments and notebooks share,
//! named on the command line instead of a path.
//!
//! - `cornell`: identical to Mitsuba 3's `mitsuba.cornell_box()` (geometry,
//!   colours, light, camera).
//! - `furnace`: the closed cube [-1,1]³ seen from inside, uniform albedo ρ and
//!   emission Le on every wall; exact answer L = Le/(1−ρ), Lₖ = ρᵏ Le.
//! - `plates`: two parallel unit squares facing each other at distance 1
//!   (the lower one emits).
//! - `corner`: two unit squares at a right angle sharing an edge (the floor
//!   emits).
//! - `cornell-glossy`: the glossy Cornell box of scenes/cornell_materials.toml
//!   (rough gold large box, glass small box, plastic floor, silver mirror
//!   panel), read from that file's text compiled in: the file is its one
//!   home.
//!
//! Parameters are set with `--set key=value`; a value is a number (all three
//! channels) or `[r,g,b]`.

use super::{box_quads, Camera, Material, MaterialId, Scene, Shape, Surface};
use crate::error::{Error, Result};
use crate::radiance::Rgb;
use glam::DVec3;

/// The built-in scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Builtin {
    /// Mitsuba 3's Cornell box.
    Cornell,
    /// Closed cube with uniform albedo and emission.
    Furnace,
    /// Two parallel unit squares at distance 1.
    Plates,
    /// Two unit squares at a right angle sharing an edge.
    Corner,
    /// The glossy Cornell box, scenes/cornell_materials.toml.
    CornellGlossy,
}

/// The text of scenes/cornell_materials.toml, the built-in `cornell-glossy`.
pub const CORNELL_GLOSSY_TOML: &str = include_str!("../../scenes/cornell_materials.toml");

/// Albedo of Mitsuba's `white` material.
pub const CORNELL_WHITE: Rgb = Rgb([0.885809, 0.698859, 0.666422]);
/// Albedo of Mitsuba's `red` material.
pub const CORNELL_RED: Rgb = Rgb([0.570068, 0.0430135, 0.0443706]);
/// Albedo of Mitsuba's `green` material.
pub const CORNELL_GREEN: Rgb = Rgb([0.105421, 0.37798, 0.076425]);
/// Radiance of the Cornell box light.
pub const CORNELL_LIGHT: Rgb = Rgb([18.387, 13.9873, 6.75357]);

impl Builtin {
    /// Names accepted on the command line.
    pub const NAMES: [&'static str; 5] =
        ["cornell", "furnace", "plates", "corner", "cornell-glossy"];

    /// The built-in of this name, if any.
    pub fn from_name(name: &str) -> Option<Builtin> {
        match name {
            "cornell" => Some(Builtin::Cornell),
            "furnace" => Some(Builtin::Furnace),
            "plates" => Some(Builtin::Plates),
            "corner" => Some(Builtin::Corner),
            "cornell-glossy" => Some(Builtin::CornellGlossy),
            _ => None,
        }
    }

    /// Its command-line name.
    pub fn name(self) -> &'static str {
        match self {
            Builtin::Cornell => "cornell",
            Builtin::Furnace => "furnace",
            Builtin::Plates => "plates",
            Builtin::Corner => "corner",
            Builtin::CornellGlossy => "cornell-glossy",
        }
    }

    /// Parameters this built-in accepts, with their defaults.
    pub fn parameters(self) -> &'static [(&'static str, &'static str)] {
        match self {
            Builtin::Cornell | Builtin::CornellGlossy => &[],
            Builtin::Furnace => &[("albedo", "0.5"), ("emission", "1")],
            Builtin::Plates | Builtin::Corner => &[("albedo", "0.5"), ("emission", "1")],
        }
    }

    /// Builds the scene with `key=value` parameters applied.
    pub fn build(self, params: &[(String, String)]) -> Result<Scene> {
        let source = format!("builtin:{}", self.name());
        let mut albedo = Rgb::splat(0.5);
        let mut emission = Rgb::ONE;
        for (key, value) in params {
            let allowed: Vec<&str> = self.parameters().iter().map(|p| p.0).collect();
            let target = match key.as_str() {
                "albedo" if allowed.contains(&"albedo") => &mut albedo,
                "emission" if allowed.contains(&"emission") => &mut emission,
                _ => {
                    let valid = if allowed.is_empty() {
                        format!("`{}` has no parameters", self.name())
                    } else {
                        format!("valid keys are {}", allowed.join(", "))
                    };
                    return Err(Error::Scene {
                        file: source,
                        field: key.clone(),
                        reason: format!("unknown parameter; {valid}"),
                    });
                }
            };
            *target = parse_rgb(value).ok_or_else(|| Error::Scene {
                file: source.clone(),
                field: key.clone(),
                reason: format!(
                    "`{value}` is not a number or [r,g,b] list of numbers (e.g. {key}=0.9 or {key}=[0.9,0.8,0.7])"
                ),
            })?;
        }
        let scene = match self {
            Builtin::Cornell => cornell(),
            Builtin::Furnace => furnace(albedo, emission),
            Builtin::Plates => plates(albedo, emission),
            Builtin::Corner => corner(albedo, emission),
            Builtin::CornellGlossy => {
                return super::file::parse_scene(CORNELL_GLOSSY_TOML, &source)
            }
        };
        Ok(Scene { source, ..scene })
    }
}

/// Parses `0.5` or `[0.1, 0.2, 0.3]`.
pub fn parse_rgb(s: &str) -> Option<Rgb> {
    let t = s.trim();
    if let Some(inner) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        let parts: Vec<f64> = inner
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()?;
        (parts.len() == 3).then(|| Rgb::new(parts[0], parts[1], parts[2]))
    } else {
        t.parse::<f64>().ok().map(Rgb::splat)
    }
}

fn material(name: &str, albedo: Rgb, emission: Rgb) -> Material {
    Material {
        name: name.into(),
        albedo,
        emission,
        bsdf: None,
    }
}

fn quad(name: &str, m: u32, o: [f64; 3], u: [f64; 3], v: [f64; 3]) -> Surface {
    Surface {
        name: name.into(),
        shape: Shape::Quad {
            origin: o.into(),
            u: u.into(),
            v: v.into(),
        },
        material: MaterialId(m),
    }
}

/// Mitsuba 3's `cornell_box()`: the rectangles and cube transforms of its
/// scene dictionary, written out as origins and edges.
pub fn cornell() -> Scene {
    let (white, red, green, light) = (0, 1, 2, 3);
    let mut surfaces = vec![
        quad(
            "floor",
            white,
            [-1.0, -1.0, 1.0],
            [2.0, 0.0, 0.0],
            [0.0, 0.0, -2.0],
        ),
        quad(
            "ceiling",
            white,
            [-1.0, 1.0, -1.0],
            [2.0, 0.0, 0.0],
            [0.0, 0.0, 2.0],
        ),
        quad(
            "back",
            white,
            [-1.0, -1.0, -1.0],
            [2.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
        ),
        quad(
            "green_wall",
            green,
            [1.0, -1.0, -1.0],
            [0.0, 0.0, 2.0],
            [0.0, 2.0, 0.0],
        ),
        quad(
            "red_wall",
            red,
            [-1.0, -1.0, 1.0],
            [0.0, 0.0, -2.0],
            [0.0, 2.0, 0.0],
        ),
        quad(
            "light",
            light,
            [-0.23, 0.99, -0.18],
            [0.46, 0.0, 0.0],
            [0.0, 0.0, 0.38],
        ),
    ];
    let small = [
        [0.2868914, 0.0, -0.0877115, 0.335],
        [0.0, 0.3, 0.0, -0.7],
        [0.0877115, 0.0, 0.2868914, 0.38],
    ];
    let large = [
        [0.2849098, 0.0, 0.0939491, -0.33],
        [0.0, 0.61, 0.0, -0.4],
        [-0.0939491, 0.0, 0.2849098, -0.28],
    ];
    const FACES: [&str; 6] = ["front", "back", "right", "left", "top", "bottom"];
    for (name, m) in [("small_box", small), ("large_box", large)] {
        for (face, shape) in FACES.iter().zip(box_quads(m)) {
            surfaces.push(Surface {
                name: format!("{name}_{face}"),
                shape,
                material: MaterialId(white),
            });
        }
    }
    Scene {
        source: "builtin:cornell".into(),
        materials: vec![
            material("white", CORNELL_WHITE, Rgb::ZERO),
            material("red", CORNELL_RED, Rgb::ZERO),
            material("green", CORNELL_GREEN, Rgb::ZERO),
            material("light", CORNELL_WHITE, CORNELL_LIGHT),
        ],
        surfaces,
        camera: Some(Camera::default()),
        point_lights: Vec::new(),
        environment: None,
    }
}

/// The closed cube [-1,1]³ with inward-facing walls.
pub fn furnace(albedo: impl Into<Rgb>, emission: impl Into<Rgb>) -> Scene {
    let (albedo, emission) = (albedo.into(), emission.into());
    const NAMES: [&str; 6] = ["front", "back", "right", "left", "ceiling", "floor"];
    let identity = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];
    let surfaces = box_quads(identity)
        .iter()
        .zip(NAMES)
        .map(|(q, name)| {
            let Shape::Quad { origin, u, v } = *q else {
                unreachable!("box_quads makes quads")
            };
            // Swapping the edges flips the normal inward.
            Surface {
                name: name.into(),
                shape: Shape::Quad { origin, u: v, v: u },
                material: MaterialId(0),
            }
        })
        .collect();
    Scene {
        source: "builtin:furnace".into(),
        materials: vec![material("wall", albedo, emission)],
        surfaces,
        camera: Some(Camera {
            eye: DVec3::new(0.0, 0.0, 0.9),
            look_at: DVec3::new(0.0, 0.0, -1.0),
            up: DVec3::Y,
            fov_deg: 90.0,
            resolution: [64, 64],
        }),
        point_lights: Vec::new(),
        environment: None,
    }
}

/// Two parallel unit squares facing each other at distance 1.
pub fn plates(albedo: impl Into<Rgb>, emission: impl Into<Rgb>) -> Scene {
    let (albedo, emission) = (albedo.into(), emission.into());
    Scene {
        source: "builtin:plates".into(),
        materials: vec![
            material("emitter", albedo, emission),
            material("receiver", albedo, Rgb::ZERO),
        ],
        surfaces: vec![
            quad(
                "lower",
                0,
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
            ),
            quad(
                "upper",
                1,
                [0.0, 0.0, 1.0],
                [0.0, 1.0, 0.0],
                [1.0, 0.0, 0.0],
            ),
        ],
        camera: None,
        point_lights: Vec::new(),
        environment: None,
    }
}

/// Two unit squares at a right angle sharing the edge x = z = 0.
pub fn corner(albedo: impl Into<Rgb>, emission: impl Into<Rgb>) -> Scene {
    let (albedo, emission) = (albedo.into(), emission.into());
    Scene {
        source: "builtin:corner".into(),
        materials: vec![
            material("emitter", albedo, emission),
            material("receiver", albedo, Rgb::ZERO),
        ],
        surfaces: vec![
            quad(
                "floor",
                0,
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
            ),
            quad("wall", 1, [0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
        ],
        camera: None,
        point_lights: Vec::new(),
        environment: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cornell_walls_face_into_the_box_and_light_faces_down() {
        let s = cornell();
        for surf in &s.surfaces[..5] {
            let n = surf.shape.try_normal().unwrap();
            let c = surf.shape.corners().iter().sum::<DVec3>() / 4.0;
            assert!(n.dot(-c) > 0.0, "{} faces outward", surf.name);
        }
        let n = s.surfaces[5].shape.try_normal().unwrap();
        assert!((n - DVec3::NEG_Y).length() < 1e-12);
        assert_eq!(s.surfaces.len(), 18);
    }

    #[test]
    fn furnace_walls_face_inward() {
        let s = furnace([0.5; 3], Rgb::ONE);
        for surf in &s.surfaces {
            let n = surf.shape.try_normal().unwrap();
            let c = surf.shape.corners().iter().sum::<DVec3>() / 4.0;
            assert!(n.dot(c) < -0.99, "{} faces outward", surf.name);
        }
        assert!((s.total_area() - 24.0).abs() < 1e-12);
    }

    #[test]
    fn parameters_parse_and_unknown_keys_are_refused() {
        let s = Builtin::Furnace
            .build(&[("albedo".into(), "[0.9, 0.8, 0.7]".into())])
            .unwrap();
        assert_eq!(s.materials[0].albedo, Rgb([0.9, 0.8, 0.7]));
        let e = Builtin::Furnace
            .build(&[("albedox".into(), "0.9".into())])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("albedox") && e.contains("albedo, emission"),
            "{e}"
        );
        let e = Builtin::Cornell
            .build(&[("albedo".into(), "0.9".into())])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no parameters"), "{e}");
    }
}
