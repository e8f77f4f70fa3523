//! A synthetic sky for tests, experiments and the Mitsuba comparison: a
//! sun disc in a gradient sky, written as a latitude-longitude EXR in
//! exactly the orientation [`super::EnvMap::eval`] reads (E1)–(E3).

use super::{pixel_uv, uv_to_direction};
use crate::radiance::Rgb;
use glam::DVec3;
use std::f64::consts::PI;
use std::path::Path;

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
