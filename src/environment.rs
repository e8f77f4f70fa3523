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

/// A sun disc in a gradient sky, for synthetic maps: what
/// [`write_sun_sky_map`] writes and what later comparisons render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SunSky {
    /// Unit direction toward the sun's centre (world space, +y up).
    pub sun_dir: DVec3,
    /// Angular radius of the disc, radians (the real sun: 0.00465; keep it
    /// above about a pixel spacing, π/(height − 1), for the disc to show).
    pub sun_half_angle: f64,
    /// Radiance inside the disc, added to the sky, W/(m²·sr).
    pub sun_radiance: Rgb,
    /// Sky straight up (+y).
    pub zenith: Rgb,
    /// Sky at the horizon; linear in d_y from horizon to zenith.
    pub horizon: Rgb,
    /// Below the horizon (d_y < 0), constant.
    pub ground: Rgb,
}

impl SunSky {
    /// The sky without the sun in direction `d` (unit): horizon + (zenith −
    /// horizon)·d_y above the horizon, ground below.
    pub fn sky(&self, d: DVec3) -> Rgb {
        if d.y >= 0.0 {
            self.horizon + (self.zenith - self.horizon) * d.y
        } else {
            self.ground
        }
    }

    /// Fraction of pixel (col, row)'s footprint covered by the sun disc:
    /// the footprint is the column's u range and the row's θ band (half a
    /// row spacing either side, clipped at the poles), the fraction of its
    /// solid angle inside the disc from a 32 × 32 stratified grid in
    /// (u, cos θ).
    fn sun_coverage(&self, width: usize, height: usize, col: usize, row: usize) -> f64 {
        let [u, v] = pixel_uv(width, height, col, row);
        let dtheta = if height > 1 {
            PI / (height - 1) as f64
        } else {
            PI
        };
        let centre = uv_to_direction([u, v]);
        let cos_alpha = self.sun_half_angle.cos();
        let angle = centre.dot(self.sun_dir).clamp(-1.0, 1.0).acos();
        // Farthest point of the footprint from its centre (great-circle),
        // at most half a row spacing in θ plus half a column in φ.
        let reach = 0.5 * dtheta + PI / width as f64;
        if angle > self.sun_half_angle + reach {
            return 0.0;
        }
        if angle + reach < self.sun_half_angle {
            return 1.0;
        }
        let theta = PI * v;
        let (ta, tb) = (
            (theta - 0.5 * dtheta).max(0.0),
            (theta + 0.5 * dtheta).min(PI),
        );
        let (ca, cb) = (ta.cos(), tb.cos());
        let k = 32;
        let mut inside = 0usize;
        for a in 0..k {
            for b in 0..k {
                let uu = (col as f64 + (a as f64 + 0.5) / k as f64) / width as f64;
                let c = ca + (cb - ca) * (b as f64 + 0.5) / k as f64;
                let d = uv_to_direction([uu, c.clamp(-1.0, 1.0).acos() / PI]);
                inside += (d.dot(self.sun_dir) >= cos_alpha) as usize;
            }
        }
        inside as f64 / (k * k) as f64
    }

    /// The pixels of a `width × height` latitude-longitude map of this sky,
    /// in exactly the orientation [`EnvMap::eval`] reads (E3): pixel (i, j)
    /// holds the sky at its own direction plus the sun radiance × the
    /// fraction of its footprint inside the disc (so a disc of a few pixels
    /// keeps its power, Σ coverage × footprint ≈ disc solid angle).
    pub fn pixels(&self, width: usize, height: usize) -> Vec<Rgb> {
        let mut px = Vec::with_capacity(width * height);
        for row in 0..height {
            for col in 0..width {
                let d = uv_to_direction(pixel_uv(width, height, col, row));
                let cover = self.sun_coverage(width, height, col, row);
                px.push(self.sky(d) + self.sun_radiance * cover);
            }
        }
        px
    }
}

/// Writes a `width × height` latitude-longitude map (row-major pixels,
/// row 0 at +y, (E3)) as an f32 RGB OpenEXR file, atomically.
pub fn write_map(path: &Path, width: usize, height: usize, pixels: &[Rgb]) -> Result<(), String> {
    if width == 0 || height == 0 || pixels.len() != width * height {
        return Err(format!(
            "cannot write `{}`: {} pixels for a {width} × {height} map",
            path.display(),
            pixels.len()
        ));
    }
    let channels =
        exr::image::SpecificChannels::rgb(|exr::math::Vec2(x, y): exr::math::Vec2<usize>| {
            let p = pixels[y * width + x];
            (p[0] as f32, p[1] as f32, p[2] as f32)
        });
    let image = exr::image::Image::from_channels((width, height), channels);
    let mut bytes = std::io::Cursor::new(Vec::new());
    exr::image::write::WritableImage::write(&image)
        .to_buffered(&mut bytes)
        .map_err(|e| format!("cannot encode `{}` as OpenEXR: {e}", path.display()))?;
    crate::output::write_atomic(path, bytes.get_ref()).map_err(|e| e.to_string())
}

/// Writes a latitude-longitude EXR of a sun disc in a gradient sky
/// ([`SunSky::pixels`]), in exactly the orientation [`EnvMap::eval`] reads.
/// `Err` for a map under 1 × 2 pixels (one row has no θ) or a file that
/// cannot be written.
pub fn write_sun_sky_map(
    path: &Path,
    width: usize,
    height: usize,
    sun_sky: &SunSky,
) -> Result<(), String> {
    if width < 1 || height < 2 {
        return Err(format!(
            "cannot write `{}`: a {width} × {height} sun-sky map needs width ≥ 1 and height ≥ 2",
            path.display()
        ));
    }
    write_map(path, width, height, &sun_sky.pixels(width, height))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::{Pcg32, RandomStream};
    use crate::stats::dist::chi2_upper;

    /// A correct sampler fails the χ² tests at this level for 1 seed in
    /// 10 000; each test runs on a fixed stream, so it is deterministic.
    const CHI2_ALPHA: f64 = 1e-4;

    fn assert_rgb_close(got: Rgb, want: Rgb, tol: f64, what: &str) {
        let err = (got - want).map(f64::abs).max_channel();
        assert!(
            err <= tol,
            "{what}: got {:?}, want {:?}, |diff| {err:e} > tol {tol:e}",
            got.0,
            want.0
        );
    }

    /// Writes pixels as f16 RGBA (alpha 0.25, which the loader ignores).
    fn write_f16_rgba(path: &Path, width: usize, height: usize, pixels: &[Rgb]) {
        use exr::prelude::f16;
        exr::prelude::write_rgba_file(path, width, height, |x, y| {
            let p = pixels[y * width + x];
            (
                f16::from_f64(p[0]),
                f16::from_f64(p[1]),
                f16::from_f64(p[2]),
                f16::from_f64(0.25),
            )
        })
        .expect("write test EXR");
    }

    /// Writes `pixels` to `dir/name` as f32 RGB and loads it back.
    fn load_written(
        dir: &Path,
        name: &str,
        w: usize,
        h: usize,
        pixels: &[Rgb],
        scale: f64,
    ) -> EnvMap {
        let path = dir.join(name);
        write_map(&path, w, h, pixels).expect("write test EXR");
        Environment::load_map(&path, scale).expect("load test EXR")
    }

    /// The sun map of the sampling tests: 64 × 33 (rows every 5.6°, the
    /// horizon on row 16), a 3.4° sun 40° from the zenith, a blue gradient
    /// sky and a black ground (so the rows below the horizon have zero
    /// weight).
    fn sun_sky() -> SunSky {
        SunSky {
            sun_dir: DVec3::new(0.3, 0.8, -0.5).normalize(),
            sun_half_angle: 0.06,
            sun_radiance: Rgb::new(2000.0, 1800.0, 1500.0),
            zenith: Rgb::new(0.3, 0.5, 1.0),
            horizon: Rgb::new(0.9, 0.9, 1.0),
            ground: Rgb::ZERO,
        }
    }

    fn sun_sky_map() -> EnvMap {
        let dir = tempfile::tempdir().expect("temp dir");
        load_written(
            dir.path(),
            "sun.exr",
            64,
            33,
            &sun_sky().pixels(64, 33),
            1.0,
        )
    }

    // ---------------------------------------------------------------
    // Orientation and interpolation: Mitsuba's mapping (E1)–(E4).
    // ---------------------------------------------------------------

    /// (E1)/(E2) at the axes, as Mitsuba's `envmap` places them: u = 0
    /// toward −z, ¼ toward +x, ½ toward +z, ¾ toward −x; v = 0 at +y, ½ on
    /// the horizon, 1 at −y. Tolerance: a few ulps of atan2 (1e-15).
    #[test]
    fn direction_to_uv_puts_the_axes_where_mitsuba_does() {
        let cases = [
            (DVec3::new(0.0, 0.0, -1.0), [0.0, 0.5]),
            (DVec3::new(1.0, 0.0, 0.0), [0.25, 0.5]),
            (DVec3::new(0.0, 0.0, 1.0), [0.5, 0.5]),
            (DVec3::new(-1.0, 0.0, 0.0), [0.75, 0.5]),
            (DVec3::new(0.0, 3.0, -1e-300), [0.0, 0.0]),
            (DVec3::new(0.0, -1.0, -1e-300), [0.0, 1.0]),
            (DVec3::new(1.0, 1.0, 0.0), [0.25, 0.25]),
        ];
        for (d, want) in cases {
            let got = direction_to_uv(d);
            assert!(
                (got[0] - want[0]).abs() < 1e-15 && (got[1] - want[1]).abs() < 1e-15,
                "{d}: got {got:?}, want {want:?}"
            );
        }
        // (E2) inverts (E1): round trips of random directions (1e-14, a few
        // ulps through sin/cos and atan2).
        let mut rng = Pcg32::for_item(3, 0, 0);
        for _ in 0..1000 {
            let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
            let back = uv_to_direction(direction_to_uv(d));
            assert!((back - d).length() < 1e-14, "{d} → {back}");
        }
    }

    /// One bright pixel at (column 2, row 1) of an 8 × 5 map: eval returns
    /// it at the pixel's direction (E3) — u = 2.5/8, θ = 45° — half of it
    /// half-way to the next column or row, a quarter half-way to both, and
    /// nothing one pixel spacing away. A pixel in the last column reaches
    /// across u = 0 (the wrap). Tolerance 1e-12: the bilinear weights come
    /// from f64 trig (≈1e-16 relative) on values of order 10.
    #[test]
    fn map_eval_reads_a_bright_pixel_where_mitsuba_puts_it() {
        let (w, h) = (8, 5);
        let bright = Rgb::new(3.0, 5.0, 7.0);
        let mut px = vec![Rgb::ZERO; w * h];
        px[w + 2] = bright; // (2, 1)
        px[3 * w + 7] = bright * 2.0; // (7, 3), the last column
        let dir = tempfile::tempdir().expect("temp dir");
        let map = load_written(dir.path(), "one.exr", w, h, &px, 1.0);
        let env = Environment::Map(map);
        // Pixel (2, 1) sits at φ = 2π·2.5/8 = 112.5°, θ = 45°, written out.
        let (phi, theta) = (2.0 * PI * 2.5 / 8.0, PI / 4.0);
        let d = DVec3::new(
            phi.sin() * theta.sin(),
            theta.cos(),
            -phi.cos() * theta.sin(),
        );
        assert_rgb_close(env.eval(d), bright, 1e-12, "at the pixel");
        let at = |u: f64, v: f64| env.eval(uv_to_direction([u, v]));
        assert_rgb_close(
            at(3.0 / 8.0, 0.25),
            bright * 0.5,
            1e-12,
            "half a column right",
        );
        assert_rgb_close(
            at(2.0 / 8.0, 0.25),
            bright * 0.5,
            1e-12,
            "half a column left",
        );
        assert_rgb_close(at(2.5 / 8.0, 0.375), bright * 0.5, 1e-12, "half a row down");
        assert_rgb_close(
            at(3.0 / 8.0, 0.125),
            bright * 0.25,
            1e-12,
            "half-way diagonally",
        );
        assert_rgb_close(at(3.5 / 8.0, 0.25), Rgb::ZERO, 1e-12, "one column right");
        assert_rgb_close(at(2.5 / 8.0, 0.5), Rgb::ZERO, 1e-12, "one row down");
        // The wrap: pixel (7, 3) at u = 7.5/8; half of it at u = 0 (−z side,
        // between the last and the first column), none at the first column.
        assert_rgb_close(at(7.5 / 8.0, 0.75), bright * 2.0, 1e-12, "last column");
        assert_rgb_close(
            at(0.0, 0.75),
            bright,
            1e-12,
            "u = 0: half of the last column",
        );
        // u = 0.999999: x = 7.499992, weight 0.500008 on the last column.
        assert_rgb_close(
            at(0.999_999, 0.75),
            bright * (1.0 + 1.6e-5),
            1e-9,
            "just below u = 1",
        );
        assert_rgb_close(at(0.5 / 8.0, 0.75), Rgb::ZERO, 1e-12, "first column");
        // Where eval is non-zero the density is too (the cells cover the
        // bilinear support), checked at random directions.
        let mut rng = Pcg32::for_item(5, 0, 0);
        for _ in 0..20_000 {
            let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
            if !env.eval(d).is_black() {
                assert!(
                    env.pdf(d) > 0.0,
                    "eval {:?} but pdf 0 at {d}",
                    env.eval(d).0
                );
            }
        }
    }

    /// A map whose colour encodes the pixel: R = column, G = row, B =
    /// (col+1)²(row+1)², stored as f16 RGBA (integers ≤ 2048 are exact in
    /// f16; alpha 0.25 ignored). Bilinear interpolation reproduces linear
    /// functions exactly, so G = (h − 1)·v everywhere and R = the
    /// continuous column x = w·u − ½ (wrapped) except in the wrap cell,
    /// where it falls linearly from w − 1 to 0; B is the product of the two
    /// 1-D interpolants (bilinear of a separable function). Tolerance
    /// 1e-9: f64 rounding of x, y (1e-15) times values up to 1600.
    #[test]
    fn map_eval_is_bilinear_with_the_u_wrap_and_applies_scale() {
        let (w, h) = (8, 5);
        let px: Vec<Rgb> = (0..w * h)
            .map(|k| {
                let (c, r) = ((k % w) as f64, (k / w) as f64);
                Rgb::new(c, r, (c + 1.0).powi(2) * (r + 1.0).powi(2))
            })
            .collect();
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("code.exr");
        write_f16_rgba(&path, w, h, &px);
        let scale = 2.5;
        let map = Environment::load_map(&path, scale).expect("load");
        assert_eq!((map.width(), map.height()), (w, h));
        let env = Environment::Map(map);
        let lerp_col = |x: f64, f: &dyn Fn(f64) -> f64| {
            let x0 = x.floor();
            let x1 = if x0 as usize + 1 == w { 0.0 } else { x0 + 1.0 };
            f(x0) * (1.0 - (x - x0)) + f(x1) * (x - x0)
        };
        let lerp_row = |y: f64, f: &dyn Fn(f64) -> f64| {
            let y0 = y.floor().min((h - 2) as f64);
            f(y0) * (1.0 - (y - y0)) + f(y0 + 1.0) * (y - y0)
        };
        let expect = |d: DVec3| -> Rgb {
            // Written from (E1) and (E4) of docs/environment.md.
            let u = d.x.atan2(-d.z) / (2.0 * PI);
            let v = (d.y / d.length()).acos() / PI;
            let x = (u * w as f64 - 0.5).rem_euclid(w as f64);
            let y = v * (h - 1) as f64;
            let r = lerp_col(x, &|c| c);
            let b = lerp_col(x, &|c| (c + 1.0).powi(2)) * lerp_row(y, &|r| (r + 1.0).powi(2));
            Rgb::new(r, y, b) * scale
        };
        // The axes: −z is u = 0 (x = 7.5, half-way through the wrap), +x is
        // x = 1.5, +z x = 3.5, −x x = 5.5; the poles are rows 0 and 4.
        let r_at = |d: DVec3| env.eval(d)[0] / scale;
        assert!((r_at(DVec3::new(0.0, 0.0, -1.0)) - 3.5).abs() < 1e-12);
        assert!((r_at(DVec3::new(1.0, 0.0, 0.0)) - 1.5).abs() < 1e-12);
        assert!((r_at(DVec3::new(0.0, 0.0, 1.0)) - 3.5).abs() < 1e-12);
        assert!((r_at(DVec3::new(-1.0, 0.0, 0.0)) - 5.5).abs() < 1e-12);
        assert!((env.eval(DVec3::new(0.0, 0.0, 1.0))[1] / scale - 2.0).abs() < 1e-12);
        assert!(
            env.eval(DVec3::new(0.02, 1.0, 0.01))[1] / scale < 0.03,
            "+y is row 0"
        );
        assert!(
            env.eval(DVec3::new(1e-9, -1.0, 0.0))[1] / scale > 3.99,
            "−y is row 4"
        );
        let mut rng = Pcg32::for_item(4, 0, 0);
        for _ in 0..5000 {
            let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]) * 3.0;
            assert_rgb_close(env.eval(d), expect(d), 1e-9, &format!("at {d}"));
        }
    }

    /// A 1 × 1 map is a constant sky and a 1 × 3 map is constant in u;
    /// both sample consistently (χ² and mass checks below cover the
    /// density; here eval only, exact up to rounding).
    #[test]
    fn map_one_pixel_and_one_column_maps_are_constant_where_they_should_be() {
        let one = EnvMap::from_pixels(1, 1, vec![Rgb::new(0.5, 1.0, 2.0)], 3.0).expect("1×1");
        let col = EnvMap::from_pixels(1, 3, vec![Rgb::ONE, Rgb::splat(2.0), Rgb::splat(4.0)], 1.0)
            .expect("1×3");
        let mut rng = Pcg32::for_item(6, 0, 0);
        for _ in 0..1000 {
            let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
            assert_rgb_close(one.eval(d), Rgb::new(1.5, 3.0, 6.0), 1e-15, "1×1");
            // Rows at v = 0, ½, 1: 1 → 2 → 4 linearly in v.
            let v = direction_to_uv(d)[1];
            let want = if v < 0.5 {
                1.0 + 2.0 * v
            } else {
                2.0 + 4.0 * (v - 0.5)
            };
            assert_rgb_close(col.eval(d), Rgb::splat(want), 1e-12, "1×3");
        }
    }

    // ---------------------------------------------------------------
    // The sampling density: χ², mass, consistency (E5)–(E8).
    // ---------------------------------------------------------------

    /// Our own binning of the sphere: θ from +y in `n_theta` bands of equal
    /// cos θ, φ' = atan2(z, x) (origin +x, toward +z, unlike the map's u)
    /// in `n_phi` sectors. The map's cell edges in these angles, from (E1):
    /// θ = πj/rows and, since u = (φ' + π/2)/(2π), φ' = 2π(i + ½)/w − π/2.
    struct Bins {
        theta: Vec<f64>,
        phi: Vec<f64>,
        /// Where the density may jump: the map's cell edges (θ, φ').
        edges_theta: Vec<f64>,
        edges_phi: Vec<f64>,
    }

    impl Bins {
        fn new(n_theta: usize, n_phi: usize, env: &Environment) -> Self {
            let theta = (0..=n_theta)
                .map(|k| {
                    (1.0 - 2.0 * k as f64 / n_theta as f64)
                        .clamp(-1.0, 1.0)
                        .acos()
                })
                .collect();
            let phi = (0..=n_phi)
                .map(|k| 2.0 * PI * k as f64 / n_phi as f64)
                .collect();
            let (edges_theta, edges_phi) = match env {
                Environment::Map(m) if m.sampling.is_some() => {
                    let rows = cell_rows(m.height());
                    (
                        (0..=rows).map(|j| PI * j as f64 / rows as f64).collect(),
                        (0..m.width())
                            .map(|i| {
                                (2.0 * PI * (i as f64 + 0.5) / m.width() as f64 - 0.5 * PI)
                                    .rem_euclid(2.0 * PI)
                            })
                            .collect(),
                    )
                }
                _ => (vec![], vec![]),
            };
            Bins {
                theta,
                phi,
                edges_theta,
                edges_phi,
            }
        }

        fn dir(theta: f64, phi: f64) -> DVec3 {
            DVec3::new(
                theta.sin() * phi.cos(),
                theta.cos(),
                theta.sin() * phi.sin(),
            )
        }

        fn index(&self, d: DVec3) -> usize {
            let (n_t, n_p) = (self.theta.len() - 1, self.phi.len() - 1);
            let cos = d.y.clamp(-1.0, 1.0);
            let it = (((1.0 - cos) / 2.0 * n_t as f64) as usize).min(n_t - 1);
            let phi = d.z.atan2(d.x).rem_euclid(2.0 * PI);
            let ip = ((phi / (2.0 * PI) * n_p as f64) as usize).min(n_p - 1);
            it * n_p + ip
        }

        /// ∫ pdf dω over bin k: θ and φ' split at every cell edge inside
        /// the bin, 2 × 2 Gauss–Legendre on pdf·sin θ in each piece. Where
        /// the density is as designed (constant × 1/sin θ on each cell),
        /// pdf·sin θ is constant on each piece and the rule is exact to
        /// rounding; a density of another shape gets an O(h⁴) rule.
        fn mass(&self, k: usize, pdf: &dyn Fn(DVec3) -> f64) -> f64 {
            let n_p = self.phi.len() - 1;
            let (it, ip) = (k / n_p, k % n_p);
            let split = |lo: f64, hi: f64, edges: &[f64]| -> Vec<f64> {
                let mut v = vec![lo, hi];
                v.extend(edges.iter().copied().filter(|&e| e > lo && e < hi));
                v.sort_by(f64::total_cmp);
                v
            };
            // Each piece cut in 8 again, for the densities that are not
            // constant per piece (the uniform sphere's sin θ: the 2-point
            // rule's relative error is ≤ h⁴/4320 ≈ 4e-9 at h = 0.505/8).
            let refine = |v: Vec<f64>| -> Vec<f64> {
                let mut out = vec![v[0]];
                for w in v.windows(2) {
                    out.extend((1..=8).map(|k| w[0] + (w[1] - w[0]) * k as f64 / 8.0));
                }
                out
            };
            let ts = refine(split(self.theta[it], self.theta[it + 1], &self.edges_theta));
            let ps = split(self.phi[ip], self.phi[ip + 1], &self.edges_phi);
            let g = 0.5 / 3f64.sqrt();
            let mut sum = 0.0;
            for t in ts.windows(2) {
                for p in ps.windows(2) {
                    let (tm, th) = (0.5 * (t[0] + t[1]), t[1] - t[0]);
                    let (pm, ph) = (0.5 * (p[0] + p[1]), p[1] - p[0]);
                    for a in [-g, g] {
                        for b in [-g, g] {
                            let theta = tm + a * th;
                            sum +=
                                0.25 * th * ph * pdf(Self::dir(theta, pm + b * ph)) * theta.sin();
                        }
                    }
                }
            }
            sum
        }
    }

    /// χ² of `n` samples of `env` against its pdf over [`Bins`]: bins of
    /// expected count < 5 pooled into one (itself added to the smallest
    /// remaining bin if still < 5); a sample in a bin of zero mass fails
    /// outright. Returns (χ², dof, p, Σ mass).
    fn chi2_sample_vs_pdf(env: &Environment, n: usize, seed: u64) -> (f64, usize, f64, f64) {
        let bins = Bins::new(16, 32, env);
        let cells = (bins.theta.len() - 1) * (bins.phi.len() - 1);
        let mut counts = vec![0usize; cells];
        let mut rng = Pcg32::for_item(seed, 0, 0);
        for _ in 0..n {
            let s = env.sample([rng.next_f64(), rng.next_f64()]);
            assert!(
                s.pdf > 0.0 && s.pdf.is_finite(),
                "pdf {} at {}",
                s.pdf,
                s.dir
            );
            counts[bins.index(s.dir)] += 1;
        }
        let masses: Vec<f64> = (0..cells).map(|k| bins.mass(k, &|d| env.pdf(d))).collect();
        let total_mass: f64 = masses.iter().sum();
        let (mut obs, mut exp) = (Vec::new(), Vec::new());
        let (mut pool_o, mut pool_e) = (0usize, 0.0);
        for (&o, &m) in counts.iter().zip(&masses) {
            let e = m * n as f64;
            if m == 0.0 {
                assert_eq!(o, 0, "{o} samples in a bin of zero density");
            } else if e < 5.0 {
                pool_o += o;
                pool_e += e;
            } else {
                obs.push(o);
                exp.push(e);
            }
        }
        if pool_e >= 5.0 {
            obs.push(pool_o);
            exp.push(pool_e);
        } else if pool_e > 0.0 {
            let k = (0..exp.len())
                .min_by(|&a, &b| exp[a].total_cmp(&exp[b]))
                .expect("a bin");
            obs[k] += pool_o;
            exp[k] += pool_e;
        }
        let chi2: f64 = obs
            .iter()
            .zip(&exp)
            .map(|(&o, &e)| (o as f64 - e).powi(2) / e)
            .sum();
        let dof = obs.len() - 1;
        (chi2, dof, chi2_upper(dof as f64, chi2), total_mass)
    }

    /// The sun map: a 3.4° sun holding most of the luminance, a gradient
    /// sky, a black ground (zero-weight rows), the poles; 10⁶ samples over
    /// 512 bins of our own (16 bands of cos θ × 32 sectors of φ' from +x).
    #[test]
    fn map_sampling_chi2_against_its_pdf_on_sun_and_sky() {
        let env = Environment::Map(sun_sky_map());
        let (chi2, dof, p, mass) = chi2_sample_vs_pdf(&env, 1_000_000, 17);
        println!("sun-sky map 64×33: χ² = {chi2:.1} ({dof} dof), p = {p:.3}");
        // Σ of the exact per-bin masses is 1 to rounding (512 bins × ~16
        // pieces, each ~1e-16 relative).
        assert!((mass - 1.0).abs() < 1e-10, "pdf integrates to {mass}");
        assert!(p > CHI2_ALPHA, "χ² = {chi2} ({dof} dof), p = {p}");
    }

    /// Maps at the edges of the construction: light only on the north-pole
    /// row (the density ∝ 1/sin θ at the pole), only on the horizon row
    /// (every other cell row zero), a 1 × 1 map, a 1 × 3 map, and a map of
    /// one row (cells spanning the whole θ range). 2·10⁵ samples each.
    #[test]
    fn map_sampling_chi2_on_poles_zero_rows_and_tiny_maps() {
        let (w, h) = (16, 9);
        let row_only = |r: usize| -> Vec<Rgb> {
            (0..w * h)
                .map(|k| {
                    if k / w == r {
                        Rgb::new(1.0, 2.0, 0.5) * (1.0 + (k % w) as f64)
                    } else {
                        Rgb::ZERO
                    }
                })
                .collect()
        };
        let maps = [
            (
                "north pole row",
                EnvMap::from_pixels(w, h, row_only(0), 1.0),
            ),
            ("horizon row", EnvMap::from_pixels(w, h, row_only(4), 1.0)),
            ("1×1", EnvMap::from_pixels(1, 1, vec![Rgb::ONE], 1.0)),
            (
                "1×3",
                EnvMap::from_pixels(1, 3, vec![Rgb::ONE, Rgb::ZERO, Rgb::splat(3.0)], 1.0),
            ),
            (
                "5×1",
                EnvMap::from_pixels(5, 1, (0..5).map(|i| Rgb::splat(i as f64)).collect(), 1.0),
            ),
        ];
        for (i, (name, map)) in maps.into_iter().enumerate() {
            let env = Environment::Map(map.expect("valid map"));
            let (chi2, dof, p, mass) = chi2_sample_vs_pdf(&env, 200_000, 30 + i as u64);
            println!("{name}: χ² = {chi2:.1} ({dof} dof), p = {p:.3}, mass {mass}");
            assert!(
                (mass - 1.0).abs() < 1e-10,
                "{name}: pdf integrates to {mass}"
            );
            assert!(p > CHI2_ALPHA, "{name}: χ² = {chi2} ({dof} dof), p = {p}");
        }
    }

    /// The constant sky: uniform over the sphere (E8); every one of our 512
    /// bins has the same mass 1/512, found by the quadrature to ≤ 4e-9
    /// relative (the 2-point rule on sin θ, see [`Bins::mass`]).
    #[test]
    fn constant_sky_chi2_against_the_uniform_sphere() {
        let env = Environment::Constant {
            radiance: Rgb::new(0.2, 0.3, 0.5),
        };
        let (chi2, dof, p, mass) = chi2_sample_vs_pdf(&env, 200_000, 41);
        println!("constant sky: χ² = {chi2:.1} ({dof} dof), p = {p:.3}");
        assert!((mass - 1.0).abs() < 1e-8, "pdf integrates to {mass}");
        assert!(p > CHI2_ALPHA, "χ² = {chi2} ({dof} dof), p = {p}");
        let s = env.sample([0.3, 0.7]);
        assert_eq!(s.radiance, Rgb::new(0.2, 0.3, 0.5));
        assert_eq!(s.pdf, PDF_UNIFORM_SPHERE);
        assert!((s.dir.length() - 1.0).abs() < 1e-15);
    }

    /// What sample() returns is what eval() and pdf() say at its
    /// direction: radiance to 1e-10 relative (eval from the (u, v) the
    /// sample was drawn at vs from the direction: one round trip through
    /// (E1)/(E2) moves u by ~1e-15, times the map's steepest relative slope,
    /// the sun's edge: 2000 against a sky of ~1 across 1/64 in u, 1.3e5),
    /// pdf to 1e-9 relative (the same, through the
    /// 1/sin θ of a direction near the pole, where sin θ loses ~1e-12 of
    /// relative precision at θ ~ 1e-4).
    #[test]
    fn map_sample_radiance_and_pdf_match_eval_and_pdf() {
        let env = Environment::Map(sun_sky_map());
        let mut rng = Pcg32::for_item(8, 0, 0);
        let mut worst = (0.0f64, 0.0f64);
        for _ in 0..100_000 {
            let s = env.sample([rng.next_f64(), rng.next_f64()]);
            assert!((s.dir.length() - 1.0).abs() < 1e-14);
            let l = env.eval(s.dir);
            let dl = (s.radiance - l).map(f64::abs).max_channel() / l.max_channel().max(1e-300);
            let dp = (s.pdf - env.pdf(s.dir)).abs() / s.pdf;
            worst = (worst.0.max(dl), worst.1.max(dp));
        }
        assert!(
            worst.0 < 1e-10,
            "radiance differs by {:e} relative",
            worst.0
        );
        assert!(worst.1 < 1e-9, "pdf differs by {:e} relative", worst.1);
        println!(
            "sample vs eval/pdf: worst relative radiance {:e}, pdf {:e}",
            worst.0, worst.1
        );
    }

    /// A black map (all zero, or scale 0) cannot be importance sampled:
    /// uniform over the sphere, with a note saying so.
    #[test]
    fn map_black_falls_back_to_the_uniform_sphere_with_a_note() {
        for map in [
            EnvMap::from_pixels(4, 3, vec![Rgb::ZERO; 12], 1.0),
            EnvMap::from_pixels(4, 3, vec![Rgb::ONE; 12], 0.0),
        ] {
            let map = map.expect("valid");
            let note = map.sampling_note().expect("a note for a black map");
            assert!(
                note.contains("black") && note.contains("uniformly"),
                "{note}"
            );
            let env = Environment::Map(map);
            let s = env.sample([0.25, 0.5]);
            assert_eq!(s.pdf, PDF_UNIFORM_SPHERE);
            assert_eq!(env.pdf(DVec3::new(0.3, -0.2, 0.9)), PDF_UNIFORM_SPHERE);
            assert!(s.radiance.is_black());
            let (chi2, dof, p, _) = chi2_sample_vs_pdf(&env, 50_000, 51);
            assert!(p > CHI2_ALPHA, "χ² = {chi2} ({dof} dof), p = {p}");
        }
        assert!(sun_sky_map().sampling_note().is_none());
    }

    // ---------------------------------------------------------------
    // Importance sampling against uniform sampling.
    // ---------------------------------------------------------------

    /// ∫ L(ω) cos⁺θ dω (irradiance on an upward plate, normal +y) of a map
    /// by quadrature over its eval cells in (s, v): 4 × 4 Gauss–Legendre
    /// per cell on L · max(cos θ, 0) · 2π² sin θ. L is bilinear inside a
    /// cell and the horizon is a cell edge (v = ½ on a 33-row map), so the
    /// integrand is smooth on each cell and the rule's error is far below
    /// the Monte Carlo errors compared with it (< 1e-8 relative).
    fn irradiance_by_quadrature(map: &EnvMap) -> Rgb {
        let (w, rows) = (map.width(), cell_rows(map.height()));
        let nodes = [
            (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
            (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
            (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
            (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
        ];
        let (du, dv) = (1.0 / w as f64, 1.0 / rows as f64);
        let mut sum = Rgb::ZERO;
        for j in 0..rows {
            for i in 0..w {
                for &(a, wa) in &nodes {
                    for &(b, wb) in &nodes {
                        let u = (i as f64 + 0.5 * (1.0 + a)) * du + 0.5 * du;
                        let v = (j as f64 + 0.5 * (1.0 + b)) * dv;
                        let theta = PI * v;
                        let f = theta.cos().max(0.0) * 2.0 * PI * PI * theta.sin();
                        sum += map.eval_uv([u, v]) * (f * 0.25 * wa * wb * du * dv);
                    }
                }
            }
        }
        sum
    }

    /// Mean and standard error of the luminance of f over n samples.
    fn mean_se(values: impl Iterator<Item = f64>) -> (f64, f64, f64, usize) {
        let (mut n, mut mean, mut m2) = (0usize, 0.0, 0.0);
        for x in values {
            n += 1;
            let d = x - mean;
            mean += d / n as f64;
            m2 += d * (x - mean);
        }
        let var = m2 / (n - 1) as f64;
        (mean, (var / n as f64).sqrt(), var, n)
    }

    /// Irradiance on an upward plate under the sun map, luminance of
    /// ∫ L cos⁺θ dω: the importance-sampled and the uniform-sphere
    /// estimates (2·10⁵ samples each) agree within 4 combined standard
    /// errors, each is within 4 of its own standard errors of the
    /// quadrature value, and importance sampling has the lower variance.
    #[test]
    fn map_importance_sampling_beats_uniform_for_irradiance_under_the_sun() {
        let map = sun_sky_map();
        let reference = irradiance_by_quadrature(&map).luminance();
        let env = Environment::Map(map);
        let n = 200_000;
        let mut rng = Pcg32::for_item(61, 0, 0);
        let is = mean_se((0..n).map(|_| {
            let s = env.sample([rng.next_f64(), rng.next_f64()]);
            s.radiance.luminance() * s.dir.y.max(0.0) / s.pdf
        }));
        let mut rng = Pcg32::for_item(62, 0, 0);
        let uni = mean_se((0..n).map(|_| {
            let d = sample_uniform_sphere([rng.next_f64(), rng.next_f64()]);
            env.eval(d).luminance() * d.y.max(0.0) / PDF_UNIFORM_SPHERE
        }));
        let ratio = uni.2 / is.2;
        println!(
            "irradiance (luminance): quadrature {reference:.4}, importance {:.4} ± {:.4}, \
             uniform {:.4} ± {:.4}; variance ratio uniform/importance = {ratio:.1}",
            is.0, is.1, uni.0, uni.1
        );
        let combined = (is.1 * is.1 + uni.1 * uni.1).sqrt();
        assert!(
            (is.0 - uni.0).abs() <= 4.0 * combined,
            "IS {is:?} vs uniform {uni:?}"
        );
        assert!(
            (is.0 - reference).abs() <= 4.0 * is.1,
            "IS {is:?} vs quadrature {reference}"
        );
        assert!(
            (uni.0 - reference).abs() <= 4.0 * uni.1,
            "uniform {uni:?} vs quadrature {reference}"
        );
        assert!(
            ratio > 1.0,
            "importance sampling variance {} ≥ uniform {}",
            is.2,
            uni.2
        );
    }

    // ---------------------------------------------------------------
    // The generator and the loader's messages.
    // ---------------------------------------------------------------

    /// The sun-sky generator writes the disc where eval reads it: the
    /// brightest direction is the sun's, eval there is sun + sky, eval
    /// away from it is the sky; and the disc keeps its power, ∫ (map with
    /// sun − map without) dω = sun radiance × 2π(1 − cos α) within 1%
    /// (the footprint coverage from a 32 × 32 grid and the box footprint vs
    /// the bilinear hat, both O(1e-3) at 2.8° pixels; measured −1.9e-4 on 2026-12-16).
    #[test]
    fn sun_sky_map_puts_the_sun_where_eval_reads_it() {
        let ss = SunSky {
            sun_dir: DVec3::new(-0.6, 0.5, 0.4).normalize(),
            sun_half_angle: 0.1,
            ..sun_sky()
        };
        let (w, h) = (128, 65);
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("sunsky.exr");
        write_sun_sky_map(&path, w, h, &ss).expect("write");
        let map = Environment::load_map(&path, 1.0).expect("load");
        let sun = map.eval(ss.sun_dir);
        assert_rgb_close(
            sun,
            ss.sun_radiance + ss.sky(ss.sun_dir),
            1e-3 * 2000.0,
            "at the sun",
        );
        let away = DVec3::new(0.6, 0.5, -0.4).normalize();
        assert_rgb_close(map.eval(away), ss.sky(away), 0.02, "away from the sun");
        // The brightest pixel's direction is within a pixel of the sun.
        let k = (0..w * h)
            .max_by(|&a, &b| {
                map.pixel(a % w, a / w)
                    .luminance()
                    .total_cmp(&map.pixel(b % w, b / w).luminance())
            })
            .expect("pixels");
        let d = uv_to_direction(pixel_uv(w, h, k % w, k / w));
        assert!(
            d.angle_between(ss.sun_dir) < PI / (h - 1) as f64 * 1.5,
            "brightest pixel at {d}"
        );
        // Power of the disc.
        let no_sun = SunSky {
            sun_radiance: Rgb::ZERO,
            ..ss
        };
        let sky_map = EnvMap::from_pixels(w, h, no_sun.pixels(w, h), 1.0).expect("map");
        let sun_map = EnvMap::from_pixels(w, h, ss.pixels(w, h), 1.0).expect("map");
        let power = |m: &EnvMap| -> f64 {
            // Luminance of ∫ L dω, midpoint rule on an 8 × 8 grid in each
            // eval cell (L bilinear there, so smooth; error ~1e-4 relative).
            let (cw, rows) = (m.width(), cell_rows(m.height()));
            let k = 8;
            let mut s = 0.0;
            for j in 0..rows * k {
                for i in 0..cw * k {
                    let u = (i as f64 + 0.5) / (cw * k) as f64 + 0.5 / cw as f64;
                    let v = (j as f64 + 0.5) / (rows * k) as f64;
                    s += m.eval_uv([u, v]).luminance() * 2.0 * PI * PI * (PI * v).sin()
                        / (cw * k * rows * k) as f64;
                }
            }
            s
        };
        let got = power(&sun_map) - power(&sky_map);
        let want = ss.sun_radiance.luminance() * 2.0 * PI * (1.0 - ss.sun_half_angle.cos());
        println!(
            "sun power: {got:.4} from the map, {want:.4} analytic ({:+.2e})",
            got / want - 1.0
        );
        assert!((got / want - 1.0).abs() < 0.01, "sun power {got} vs {want}");
    }

    /// Every refusal names the file and says what to do.
    #[test]
    fn load_map_errors_name_the_file_and_the_fix() {
        let dir = tempfile::tempdir().expect("temp dir");
        let missing = dir.path().join("nowhere.exr");
        let text = dir.path().join("notes.exr");
        std::fs::write(&text, "this is not an image").expect("write");
        let empty = dir.path().join("empty.exr");
        std::fs::write(&empty, b"").expect("write");
        let grey = dir.path().join("grey.exr");
        let channels = exr::image::SpecificChannels::build()
            .with_channel("Y")
            .with_pixel_fn(|_| (0.5f32,));
        exr::image::write::WritableImage::write(&exr::image::Image::from_channels(
            (4, 2),
            channels,
        ))
        .to_file(&grey)
        .expect("write Y-only EXR");
        let good = dir.path().join("good.exr");
        write_map(&good, 2, 3, &[Rgb::ONE; 6]).expect("write");
        let cases: [(&Path, f64, &[&str]); 6] = [
            (
                &missing,
                1.0,
                &["nowhere.exr", "no such file", "check the path"],
            ),
            (
                &text,
                1.0,
                &["notes.exr", "not an OpenEXR file", "convert it"],
            ),
            (&empty, 1.0, &["empty.exr", "empty (0 bytes)"]),
            (
                &grey,
                1.0,
                &[
                    "grey.exr",
                    "no layer with R, G and B",
                    "it has: Y",
                    "RGB or RGBA",
                ],
            ),
            (dir.path(), 1.0, &["is a directory"]),
            (&good, -1.0, &["good.exr", "scale = -1", "≥ 0"]),
        ];
        for (path, scale, words) in cases {
            let err = Environment::load_map(path, scale).expect_err("must fail");
            for w in words {
                assert!(err.contains(w), "message lacks `{w}`: {err}");
            }
        }
        assert!(EnvMap::from_pixels(0, 0, vec![], 1.0)
            .expect_err("zero size")
            .contains("0 × 0"));
        assert!(write_sun_sky_map(&good, 4, 1, &sun_sky()).is_err());
        let nan = EnvMap::from_pixels(2, 1, vec![Rgb::ONE, Rgb::splat(f64::NAN)], 1.0);
        assert!(nan.expect_err("NaN").contains("column 1, row 0"));
        // The good one loads, and remembers where from.
        let map = Environment::load_map(&good, 1.0).expect("good map");
        assert_eq!(map.source(), Some(good.as_path()));
    }
}
