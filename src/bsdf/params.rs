//! Reading one scene-file material table into typed BSDF parameters, with
//! Mitsuba 3's parameter names and defaults (CONTRACT.md "Materials and
//! lights (beyond diffuse)").
//!
//! Input: the material's name and its TOML table; output: typed values or an
//! error text that names the material, the field and the fix. Every plugin
//! lists its keys first, so a typo is an error (with the nearest valid key
//! suggested), never a silently ignored parameter.

use crate::error::nearest;
use crate::radiance::Rgb;
use toml::{Table, Value};

/// Keys every material table may hold besides its plugin's parameters:
/// `bsdf` (the plugin name) and `emission` (read by the scene, not here).
pub const COMMON_KEYS: [&str; 2] = ["bsdf", "emission"];

/// Mitsuba 3's table of named indices of refraction
/// (include/mitsuba/render/ior.h: Hecht, Optics, 4th ed., ~589 nm).
pub const IOR_TABLE: [(&str, f64); 23] = [
    ("vacuum", 1.0),
    ("helium", 1.000036),
    ("hydrogen", 1.000132),
    ("air", 1.000277),
    ("carbon dioxide", 1.00045),
    ("water", 1.3330),
    ("acetone", 1.36),
    ("ethanol", 1.361),
    ("carbon tetrachloride", 1.461),
    ("glycerol", 1.4729),
    ("benzene", 1.501),
    ("silicone oil", 1.52045),
    ("bromine", 1.661),
    ("water ice", 1.31),
    ("fused quartz", 1.458),
    ("pyrex", 1.470),
    ("acrylic glass", 1.49),
    ("polypropylene", 1.49),
    ("bk7", 1.5046),
    ("sodium chloride", 1.544),
    ("amber", 1.55),
    ("pet", 1.5750),
    ("diamond", 2.419),
];

/// The index of refraction Mitsuba 3 gives a material name (case-insensitive).
pub fn lookup_ior(name: &str) -> Option<f64> {
    let lower = name.to_lowercase();
    IOR_TABLE.iter().find(|(n, _)| *n == lower).map(|&(_, v)| v)
}

/// Allowed range of a colour parameter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ColourRange {
    /// A reflectance or transmittance factor: every channel in [0, 1]
    /// (Mitsuba 3 refuses RGB reflectances outside it too).
    Unit,
    /// A non-negative physical constant (η, k): every channel ≥ 0.
    NonNegative,
}

/// One material table being read.
pub struct Params<'a> {
    /// The material's name (`[materials.NAME]`).
    pub material: &'a str,
    /// Its table.
    pub table: &'a Table,
}

impl<'a> Params<'a> {
    /// An error text naming the field `materials.NAME.field`.
    pub fn err(&self, field: &str, reason: impl std::fmt::Display) -> String {
        format!("materials.{}.{field}: {reason}", self.material)
    }

    /// Refuses any key outside `valid` and [`COMMON_KEYS`], suggesting the
    /// nearest valid one.
    pub fn check_keys(&self, plugin: &str, valid: &[&str]) -> Result<(), String> {
        let all: Vec<&str> = valid.iter().chain(COMMON_KEYS.iter()).copied().collect();
        // Sorted, so the first unknown key reported does not depend on
        // the table's iteration order.
        let mut keys: Vec<&String> = self.table.keys().collect();
        keys.sort();
        for key in keys {
            if !all.contains(&key.as_str()) {
                let hint = match nearest(key, &all) {
                    Some(s) => format!("did you mean `{s}`? "),
                    None => String::new(),
                };
                return Err(self.err(
                    key,
                    format!(
                        "unknown parameter of bsdf \"{plugin}\"; {hint}its parameters are {}",
                        valid.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Whether the key is present.
    pub fn has(&self, key: &str) -> bool {
        self.table.contains_key(key)
    }

    fn number_value(&self, key: &str, v: &Value) -> Result<f64, String> {
        let x = match v {
            Value::Float(f) => *f,
            Value::Integer(i) => *i as f64,
            _ => return Err(self.err(key, format!("expected a number, found a {}", v.type_str()))),
        };
        if !x.is_finite() {
            return Err(self.err(key, format!("{x} is not a finite number")));
        }
        Ok(x)
    }

    /// A number, if present.
    pub fn number(&self, key: &str) -> Result<Option<f64>, String> {
        self.table
            .get(key)
            .map(|v| self.number_value(key, v))
            .transpose()
    }

    /// A colour: one number (every channel) or `[r, g, b]`; `default` when
    /// absent.
    pub fn colour(&self, key: &str, default: Rgb, range: ColourRange) -> Result<Rgb, String> {
        Ok(self.opt_colour(key, range)?.unwrap_or(default))
    }

    /// A colour, if present.
    pub fn opt_colour(&self, key: &str, range: ColourRange) -> Result<Option<Rgb>, String> {
        let Some(v) = self.table.get(key) else {
            return Ok(None);
        };
        let c = match v {
            Value::Array(a) if a.len() == 3 => {
                let mut c = [0.0; 3];
                for (i, x) in a.iter().enumerate() {
                    c[i] = self.number_value(&format!("{key}[{i}]"), x)?;
                }
                Rgb(c)
            }
            Value::Float(_) | Value::Integer(_) => Rgb::splat(self.number_value(key, v)?),
            _ => {
                return Err(self.err(
                    key,
                    format!(
                        "expected a colour [r, g, b] (linear RGB) or one number, found {}",
                        describe(v)
                    ),
                ))
            }
        };
        let ok = match range {
            ColourRange::Unit => c.iter().all(|x| (0.0..=1.0).contains(x)),
            ColourRange::NonNegative => c.iter().all(|&x| x >= 0.0),
        };
        if !ok {
            let want = match range {
                ColourRange::Unit => "every channel must lie in [0, 1]",
                ColourRange::NonNegative => "every channel must be ≥ 0",
            };
            return Err(self.err(key, format!("{:?} is out of range; {want}", c.0)));
        }
        Ok(Some(c))
    }

    /// A boolean; `default` when absent.
    pub fn boolean(&self, key: &str, default: bool) -> Result<bool, String> {
        match self.table.get(key) {
            None => Ok(default),
            Some(Value::Boolean(b)) => Ok(*b),
            Some(v) => Err(self.err(
                key,
                format!("expected true or false, found {}", describe(v)),
            )),
        }
    }

    /// A string, if present.
    pub fn string(&self, key: &str) -> Result<Option<&'a str>, String> {
        match self.table.get(key) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.as_str())),
            Some(v) => Err(self.err(key, format!("expected a string, found {}", describe(v)))),
        }
    }

    /// An index of refraction, as Mitsuba 3's `lookup_ior` reads it: a
    /// positive number, or a name from [`IOR_TABLE`]; `default` (a name of
    /// that table) when absent.
    pub fn ior(&self, key: &str, default: &str) -> Result<f64, String> {
        let v = match self.table.get(key) {
            None => return Ok(lookup_ior(default).expect("default IOR names are in the table")),
            Some(v) => v,
        };
        let x = match v {
            Value::String(s) => lookup_ior(s).ok_or_else(|| {
                let names: Vec<&str> = IOR_TABLE.iter().map(|p| p.0).collect();
                let hint = match nearest(&s.to_lowercase(), &names) {
                    Some(n) => format!("did you mean \"{n}\"? "),
                    None => String::new(),
                };
                self.err(
                    key,
                    format!(
                        "unknown material name \"{s}\"; {hint}give a number or one of {}",
                        names.join(", ")
                    ),
                )
            })?,
            _ => self.number_value(key, v).map_err(|_| {
                self.err(
                    key,
                    format!(
                        "expected an index of refraction (a number, or a name such as \"bk7\"), found {}",
                        describe(v)
                    ),
                )
            })?,
        };
        if x <= 0.0 {
            return Err(self.err(key, format!("{x} is not a positive index of refraction")));
        }
        Ok(x)
    }
}

fn describe(v: &Value) -> String {
    match v {
        Value::Array(a) => format!("an array of {} elements", a.len()),
        _ => format!("a {}", v.type_str()),
    }
}
