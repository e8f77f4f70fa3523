//! Light from infinitely far away: a constant sky or a latitude-longitude
//! environment map, read exactly as Mitsuba 3's `envmap` reads it
//! (CONTRACT.md "Materials and lights (beyond diffuse)", `[environment]`).
//!
//! Input: a radiance (`Constant`) or an EXR file and a `scale` (`Map`).
//! Output, for a direction d pointing from the scene toward the sky (world
//! space, +y up): the radiance arriving from d ([`Environment::eval`]), an
//! importance-sampled direction with its radiance and solid-angle density
//! ([`Environment::sample`]), and that density ([`Environment::pdf`]).
//!
//! The equations cited as (E1)…(E9) are in `docs/environment.md`:
//! direction ↔ (u, v) (E1, E2), where the pixels sit (E3), the bilinear
//! lookup with the wrap in u (E4) — all as Mitsuba's `envmap` with its
//! default identity `to_world` — then our own sampling: a piecewise-constant
//! density over the cells between pixel centres, weight luminance × sin θ
//! (E5, E6), carried to solid angle by the Jacobian 1/(2π² sin θ) (E7);
//! the uniform sphere (E8) for the constant sky and for a black map.
//!
//! Precision: everything is f64; Mitsuba's scalar variants compute the same
//! formulas in f32, so the two agree to f32 rounding (~1e-7 relative), not
//! to the bit.

use crate::distribution::Distribution2D;
use crate::radiance::Rgb;
use glam::DVec3;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// Density of [`sample_uniform_sphere`] per unit solid angle, 1/(4π) (E8).
pub const PDF_UNIFORM_SPHERE: f64 = 1.0 / (4.0 * PI);

/// 1/(2π²): (u, v) area to solid angle, dω = 2π² sin θ du dv (E7).
const INV_TWO_PI_SQUARED: f64 = 1.0 / (2.0 * PI * PI);

/// Floor of sin θ in the density (E7): at the exact poles (a set of
/// measure zero) sin θ = 0 and the density is infinite; the floor keeps it
/// finite (≤ 1e307 for any grid under 10⁷ cells) so radiance/pdf is 0
/// there instead of NaN. `sample` and `pdf` apply the same floor.
const MIN_SIN_THETA: f64 = 1e-300;

/// The OpenEXR magic number, the first four bytes of every EXR file.
const EXR_MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];

/// A sampled direction of the environment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvSample {
    /// Unit direction from the scene toward the sky, world space.
    pub dir: DVec3,
    /// Radiance arriving from `dir`, W/(m²·sr): [`Environment::eval`] there.
    pub radiance: Rgb,
    /// Density of `dir` per unit solid angle (sr⁻¹), [`Environment::pdf`]
    /// there; > 0.
    pub pdf: f64,
}

/// Light from infinitely far away, for rays that leave the scene.
#[derive(Clone, Debug, PartialEq)]
pub enum Environment {
    /// The same radiance from every direction (Mitsuba's `constant`).
    Constant {
        /// Radiance, W/(m²·sr), linear RGB.
        radiance: Rgb,
    },
    /// A latitude-longitude map (Mitsuba's `envmap`).
    Map(EnvMap),
}

impl Environment {
    /// Radiance arriving from direction `d` (from the scene toward the sky,
    /// world space; need not be unit length, must not be zero).
    pub fn eval(&self, d: DVec3) -> Rgb {
        match self {
            Environment::Constant { radiance } => *radiance,
            Environment::Map(map) => map.eval(d),
        }
    }

    /// An importance-sampled direction from two uniforms in [0, 1): uniform
    /// over the sphere for the constant sky (E8), ∝ luminance × sin θ of
    /// the map's cells for a map (E5–E7).
    pub fn sample(&self, u: [f64; 2]) -> EnvSample {
        match self {
            Environment::Constant { radiance } => EnvSample {
                dir: sample_uniform_sphere(u),
                radiance: *radiance,
                pdf: PDF_UNIFORM_SPHERE,
            },
            Environment::Map(map) => map.sample(u),
        }
    }

    /// Density of [`Self::sample`] at direction `d`, per unit solid angle.
    pub fn pdf(&self, d: DVec3) -> f64 {
        match self {
            Environment::Constant { .. } => PDF_UNIFORM_SPHERE,
            Environment::Map(map) => map.pdf(d),
        }
    }

    /// Loads a latitude-longitude OpenEXR map (RGB or RGBA, f16 or f32;
    /// alpha is ignored, as Mitsuba's conversion to RGB drops it) with its
    /// radiance multiplied by `scale`. `Err` names the file, what is wrong
    /// and what to do about it.
    pub fn load_map(path: &Path, scale: f64) -> Result<EnvMap, String> {
        EnvMap::load(path, scale)
    }
}

/// (E1) Direction → (u, v) ∈ [0, 1) × [0, 1], Mitsuba's `envmap` with an
/// identity `to_world`: u = atan2(d_x, −d_z)/(2π) wrapped to [0, 1) (u = 0
/// toward −z, u = ¼ toward +x, ½ toward +z, ¾ toward −x), v = θ/π with θ
/// the angle from +y (v = 0 straight up). θ is computed as
/// atan2(√(d_x² + d_z²), d_y), equal to Mitsuba's acos(d_y) for a unit d and
/// accurate near the poles; `d` need not be unit length.
pub fn direction_to_uv(d: DVec3) -> [f64; 2] {
    let u = d.x.atan2(-d.z) / (2.0 * PI);
    let u = u - u.floor();
    let theta = d.x.hypot(d.z).atan2(d.y);
    // u − ⌊u⌋ of a tiny negative u rounds to 1: the same direction as 0.
    [if u >= 1.0 { 0.0 } else { u }, theta / PI]
}

/// (E2) (u, v) → unit direction, the inverse of [`direction_to_uv`]:
/// θ = πv, φ = 2πu, d = (sin φ sin θ, cos θ, −cos φ sin θ).
pub fn uv_to_direction(uv: [f64; 2]) -> DVec3 {
    let (sin_theta, cos_theta) = (PI * uv[1]).sin_cos();
    let (sin_phi, cos_phi) = (2.0 * PI * uv[0]).sin_cos();
    DVec3::new(sin_phi * sin_theta, cos_theta, -cos_phi * sin_theta)
}

/// (E3) Where pixel (col, row) of a `width × height` map sits: u at the
/// column's centre, (col + ½)/width; v = row/(height − 1), so the first row
/// lies on the north pole (+y) and the last on the south pole (−y). A map
/// of one row is constant in v; its row is given v = ½.
pub fn pixel_uv(width: usize, height: usize, col: usize, row: usize) -> [f64; 2] {
    let v = if height > 1 {
        row as f64 / (height - 1) as f64
    } else {
        0.5
    };
    [(col as f64 + 0.5) / width as f64, v]
}

/// A uniform direction on the unit sphere from two uniforms (z = 1 − 2u₀
/// about the y axis, φ = 2πu₁); density [`PDF_UNIFORM_SPHERE`] (E8).
pub fn sample_uniform_sphere(u: [f64; 2]) -> DVec3 {
    let y = 1.0 - 2.0 * u[0];
    let r = (1.0 - y * y).max(0.0).sqrt();
    let (s, c) = (2.0 * PI * u[1]).sin_cos();
    DVec3::new(r * c, y, r * s)
}

/// A latitude-longitude environment map: `width × height` linear RGB
/// pixels, row 0 at the top (+y), looked up bilinearly (E4) and sampled by
/// a piecewise-constant density over its cells (E5–E7).
#[derive(Clone, Debug, PartialEq)]
pub struct EnvMap {
    width: usize,
    height: usize,
    /// Row-major, `pixels[row * width + col]`, as stored in the file.
    pixels: Vec<Rgb>,
    scale: f64,
    source: Option<PathBuf>,
    /// Over the `width × cell_rows` cells in (s, v), s = u − 1/(2·width)
    /// wrapped; `None` when the map is black (uniform sphere instead).
    sampling: Option<Distribution2D>,
}

impl EnvMap {
    /// A map from pixels in memory (row-major, row 0 at +y), radiance ×
    /// `scale`. `Err` when the size is zero, the pixel count is not
    /// width × height, a pixel is not finite, or `scale` is negative or not
    /// finite.
    pub fn from_pixels(
        width: usize,
        height: usize,
        pixels: Vec<Rgb>,
        scale: f64,
    ) -> Result<Self, String> {
        if width == 0 || height == 0 {
            return Err(format!(
                "the map is {width} × {height} pixels; it needs at least one pixel \
                 (a latitude-longitude map is usually 2:1, e.g. 1024 × 512)"
            ));
        }
        if pixels.len() != width * height {
            return Err(format!(
                "{} pixels given for a {width} × {height} map; expected {}",
                pixels.len(),
                width * height
            ));
        }
        if !scale.is_finite() || scale < 0.0 {
            return Err(format!(
                "scale = {scale}; it must be finite and ≥ 0 (it multiplies the radiance)"
            ));
        }
        if let Some(k) = pixels.iter().position(|p| !p.is_finite()) {
            return Err(format!(
                "pixel (column {}, row {}) is {:?}; every value must be finite \
                 (replace NaN/inf pixels in the image)",
                k % width,
                k / width,
                pixels[k].0
            ));
        }
        let sampling = build_sampling(width, height, &pixels, scale);
        Ok(EnvMap {
            width,
            height,
            pixels,
            scale,
            source: None,
            sampling,
        })
    }

    /// Loads a latitude-longitude OpenEXR map: the first layer with R, G
    /// and B channels (f16, f32 or u32; A and other channels ignored), its
    /// data window row 0 at +y, radiance × `scale`. Mitsuba refuses maps
    /// under 2 × 3 pixels; smaller ones load here (a 1 × 1 map is a
    /// constant sky) but have no Mitsuba counterpart.
    pub fn load(path: &Path, scale: f64) -> Result<Self, String> {
        let name = path.display();
        let fix = "point `map` in [environment] at a latitude-longitude OpenEXR file \
                   (RGB or RGBA, f16 or f32; the path is relative to the scene file)";
        // File present, not empty, an EXR: checked first for plain messages.
        let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => {
                format!("environment map `{name}`: no such file; check the path, or {fix}")
            }
            _ => format!("environment map `{name}` cannot be read ({e}); check its permissions"),
        })?;
        if meta.is_dir() {
            return Err(format!("environment map `{name}` is a directory; {fix}"));
        }
        if meta.len() == 0 {
            return Err(format!(
                "environment map `{name}` is empty (0 bytes); write the map again, or {fix}"
            ));
        }
        let mut head = [0u8; 4];
        let magic_ok = std::fs::File::open(path)
            .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut head))
            .is_ok()
            && head == EXR_MAGIC;
        if !magic_ok {
            return Err(format!(
                "environment map `{name}` is not an OpenEXR file (it does not start with \
                 the EXR magic number 76 2f 31 01); convert it to .exr, or {fix}"
            ));
        }
        // Channels: say which there are when R, G, B are missing.
        let md = exr::meta::MetaData::read_from_file(path, false).map_err(|e| {
            format!("environment map `{name}` is not a readable OpenEXR file ({e}); {fix}")
        })?;
        let names = |h: &exr::meta::header::Header| -> Vec<String> {
            h.channels.list.iter().map(|c| c.name.to_string()).collect()
        };
        let has_rgb = md.headers.iter().any(|h| {
            let n = names(h);
            ["R", "G", "B"].iter().all(|c| n.iter().any(|x| x == c))
        });
        if !has_rgb {
            let all: Vec<String> = md.headers.iter().flat_map(names).collect();
            return Err(format!(
                "environment map `{name}` has no layer with R, G and B channels (it has: {}); \
                 save the map as RGB or RGBA",
                all.join(", ")
            ));
        }
        // Pixels of the first RGB(A) layer, widened to f64.
        type Pixels = (usize, Vec<Rgb>);
        let image = exr::prelude::read_first_rgba_layer_from_file(
            path,
            |size: exr::math::Vec2<usize>, _: &exr::image::RgbaChannels| -> Pixels {
                (size.0, vec![Rgb::ZERO; size.0 * size.1])
            },
            |(w, px): &mut Pixels,
             pos: exr::math::Vec2<usize>,
             (r, g, b, _a): (f32, f32, f32, f32)| {
                px[pos.1 * *w + pos.0] = Rgb::new(r as f64, g as f64, b as f64);
            },
        )
        .map_err(|e| format!("environment map `{name}` could not be decoded ({e}); {fix}"))?;
        let size = image.layer_data.size;
        let (_, pixels) = image.layer_data.channel_data.pixels;
        let mut map = EnvMap::from_pixels(size.0, size.1, pixels, scale)
            .map_err(|e| format!("environment map `{name}`: {e}"))?;
        map.source = Some(path.to_path_buf());
        Ok(map)
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The stored pixel (col, row), before `scale`.
    ///
    /// # Panics
    /// If col ≥ width or row ≥ height.
    pub fn pixel(&self, col: usize, row: usize) -> Rgb {
        assert!(col < self.width && row < self.height, "pixel out of range");
        self.pixels[row * self.width + col]
    }

    /// The radiance scale.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The file it was loaded from, if any.
    pub fn source(&self) -> Option<&Path> {
        self.source.as_deref()
    }

    /// Why the map is not importance sampled, if it is not: a black map
    /// (every pixel zero, or scale 0) is sampled uniformly over the sphere.
    pub fn sampling_note(&self) -> Option<String> {
        self.sampling.is_none().then(|| {
            let name = self
                .source
                .as_ref()
                .map_or("in memory".to_string(), |p| format!("`{}`", p.display()));
            format!(
                "environment map {name} is black (luminance 0 everywhere): \
                 its directions are sampled uniformly over the sphere"
            )
        })
    }

    /// (E4) Radiance at (u, v), bilinear between the four pixels around it
    /// with u wrapped (the column after the last is the first) and v
    /// clamped to [0, 1], times `scale`. Any u is accepted (wrapped).
    pub fn eval_uv(&self, uv: [f64; 2]) -> Rgb {
        let (w, h) = (self.width, self.height);
        // Columns: centres at (i + ½)/w, so shift by half a texel and wrap.
        let s = uv[0] - 0.5 / w as f64;
        let x = (s - s.floor()) * w as f64; // [0, w]
        let x0 = (x as usize).min(w - 1);
        let fx = x - x0 as f64;
        let x1 = if x0 + 1 == w { 0 } else { x0 + 1 };
        // Rows: row j at v = j/(h − 1), pole to pole.
        let (y0, y1, fy) = if h == 1 {
            (0, 0, 0.0)
        } else {
            let y = uv[1].clamp(0.0, 1.0) * (h - 1) as f64;
            let y0 = (y as usize).min(h - 2);
            (y0, y0 + 1, y - y0 as f64)
        };
        let p = |c: usize, r: usize| self.pixels[r * w + c];
        let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
        let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
        (top * (1.0 - fy) + bottom * fy) * self.scale
    }

    /// Radiance arriving from direction `d` (E1 then E4).
    pub fn eval(&self, d: DVec3) -> Rgb {
        self.eval_uv(direction_to_uv(d))
    }

    /// An importance-sampled direction: a cell ∝ its weight (E5), a uniform
    /// point of it in (u, v), carried to the sphere (E2) with density (E7);
    /// the uniform sphere (E8) for a black map.
    pub fn sample(&self, u: [f64; 2]) -> EnvSample {
        let Some(dist) = &self.sampling else {
            let dir = sample_uniform_sphere(u);
            return EnvSample {
                dir,
                radiance: self.eval(dir),
                pdf: PDF_UNIFORM_SPHERE,
            };
        };
        let ([s, v], pdf_uv) = dist.sample(u);
        // Back from the cell grid's s to u (E6): the cells start at the
        // first column's centre.
        let mut uu = s + 0.5 / self.width as f64;
        if uu >= 1.0 {
            uu -= 1.0;
        }
        let dir = uv_to_direction([uu, v]);
        let sin_theta = (PI * v).sin();
        EnvSample {
            dir,
            radiance: self.eval_uv([uu, v]),
            pdf: pdf_uv * INV_TWO_PI_SQUARED / sin_theta.max(MIN_SIN_THETA),
        }
    }

    /// Density of [`Self::sample`] at direction `d` per unit solid angle
    /// (E7): the cell's density in (u, v) over 2π² sin θ.
    pub fn pdf(&self, d: DVec3) -> f64 {
        let Some(dist) = &self.sampling else {
            return PDF_UNIFORM_SPHERE;
        };
        let [u, v] = direction_to_uv(d);
        let s = u - 0.5 / self.width as f64;
        // Wrapped into [0, 1); v = 1 (the south pole) belongs to the last row.
        let s = (s - s.floor()).min(ONE_MINUS_EPS);
        let v = v.min(ONE_MINUS_EPS);
        let sin_theta = d.x.hypot(d.z) / d.length();
        dist.pdf([s, v]) * INV_TWO_PI_SQUARED / sin_theta.max(MIN_SIN_THETA)
    }
}

/// Largest f64 below 1.
const ONE_MINUS_EPS: f64 = 1.0 - f64::EPSILON / 2.0;

/// Rows of sampling cells: one between each pair of adjacent pixel rows,
/// or one for a single-row map.
fn cell_rows(height: usize) -> usize {
    (height - 1).max(1)
}

/// (E5) The sampling distribution over the cells between pixel centres:
/// cell (i, j) spans columns i … i+1 (wrapped) and rows j … j+1; its weight
/// is the mean luminance of its four corner pixels (the mean of the
/// bilinear eval over the cell) times the mean of sin θ over its band of
/// θ. Luminance of the channels' magnitudes (equal to `Rgb::luminance` for
/// the usual non-negative maps), so every cell where eval can be non-zero
/// has a positive weight: the density covers the whole support of the
/// bilinear map and the estimates stay unbiased. `None` when every weight
/// is zero (a black map).
fn build_sampling(
    width: usize,
    height: usize,
    pixels: &[Rgb],
    scale: f64,
) -> Option<Distribution2D> {
    if scale == 0.0 {
        return None;
    }
    let lum: Vec<f64> = pixels.iter().map(|p| p.map(f64::abs).luminance()).collect();
    let rows = cell_rows(height);
    let mut weights = Vec::with_capacity(width * rows);
    for j in 0..rows {
        let (r0, r1) = (j, (j + 1).min(height - 1));
        // Mean of sin θ over θ ∈ [θ_a, θ_b]: (cos θ_a − cos θ_b)/(θ_b − θ_a),
        // positive even in the polar rows, where sin θ at the pixels is 0.
        let (ta, tb) = (
            PI * j as f64 / rows as f64,
            PI * (j + 1) as f64 / rows as f64,
        );
        let mean_sin = (ta.cos() - tb.cos()) / (tb - ta);
        for i in 0..width {
            let i1 = (i + 1) % width;
            let corners = lum[r0 * width + i]
                + lum[r0 * width + i1]
                + lum[r1 * width + i]
                + lum[r1 * width + i1];
            weights.push(0.25 * corners * mean_sin);
        }
    }
    Distribution2D::new(&weights, width, rows)
}

mod sun_sky;
pub use sun_sky::{write_map, write_sun_sky_map, SunSky};

#[cfg(test)]
mod tests;
