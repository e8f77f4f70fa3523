//! Per-channel quantities: the one type for emitted, reflected and solved
//! radiance, albedos, BSDF values and path throughputs.
//!
//! Colour is linear RGB with three channels (DESIGN "Conventions"); every
//! channel is transported independently (DESIGN (1) holds per channel), so
//! arithmetic is componentwise. `Rgb` serialises as a plain `[r, g, b]`
//! array, so scene files and JSON read exactly as they did with `[f64; 3]`.

use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Div, DivAssign, Index, IndexMut, Mul, MulAssign, Sub, SubAssign};

/// Number of colour channels.
pub const CHANNELS: usize = 3;

/// A per-channel quantity (linear RGB): radiance in W/(m²·sr), an albedo or
/// a BSDF value, depending on where it is used.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Rgb(pub [f64; CHANNELS]);

impl Rgb {
    /// All channels zero.
    pub const ZERO: Rgb = Rgb([0.0; CHANNELS]);
    /// All channels one.
    pub const ONE: Rgb = Rgb([1.0; CHANNELS]);

    /// From three channels.
    pub const fn new(r: f64, g: f64, b: f64) -> Self {
        Rgb([r, g, b])
    }

    /// The same value in every channel.
    pub const fn splat(v: f64) -> Self {
        Rgb([v; CHANNELS])
    }

    /// The channels as an array.
    pub const fn to_array(self) -> [f64; CHANNELS] {
        self.0
    }

    /// Each channel through `f`.
    pub fn map(self, f: impl Fn(f64) -> f64) -> Self {
        Rgb(self.0.map(f))
    }

    /// Channel by channel `f(self[c], other[c])`.
    pub fn zip_map(self, other: Rgb, f: impl Fn(f64, f64) -> f64) -> Self {
        Rgb(std::array::from_fn(|c| f(self.0[c], other.0[c])))
    }

    /// The largest channel.
    pub fn max_channel(self) -> f64 {
        self.0.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// The smallest channel.
    pub fn min_channel(self) -> f64 {
        self.0.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Mean of the channels.
    pub fn mean(self) -> f64 {
        self.0.iter().sum::<f64>() / CHANNELS as f64
    }

    /// Luminance Y of linear sRGB (Rec. 709 primaries): 0.2126 R + 0.7152 G
    /// + 0.0722 B, the weight Mitsuba 3 and pbrt-v4 use for importance.
    pub fn luminance(self) -> f64 {
        0.2126 * self.0[0] + 0.7152 * self.0[1] + 0.0722 * self.0[2]
    }

    /// True when every channel is exactly zero.
    pub fn is_black(self) -> bool {
        self.0.iter().all(|&v| v == 0.0)
    }

    /// True when every channel is finite.
    pub fn is_finite(self) -> bool {
        self.0.iter().all(|v| v.is_finite())
    }

    /// Iterator over the channels.
    pub fn iter(&self) -> std::slice::Iter<'_, f64> {
        self.0.iter()
    }
}

impl From<[f64; CHANNELS]> for Rgb {
    fn from(a: [f64; CHANNELS]) -> Self {
        Rgb(a)
    }
}

impl From<f64> for Rgb {
    /// The same value in every channel (a grey).
    fn from(v: f64) -> Self {
        Rgb::splat(v)
    }
}

impl From<Rgb> for [f64; CHANNELS] {
    fn from(v: Rgb) -> Self {
        v.0
    }
}

impl<'a> IntoIterator for &'a Rgb {
    type Item = &'a f64;
    type IntoIter = std::slice::Iter<'a, f64>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

impl Index<usize> for Rgb {
    type Output = f64;
    fn index(&self, c: usize) -> &f64 {
        &self.0[c]
    }
}

impl IndexMut<usize> for Rgb {
    fn index_mut(&mut self, c: usize) -> &mut f64 {
        &mut self.0[c]
    }
}

/// Componentwise binary operators (`Rgb ∘ Rgb`) and their assigning forms.
macro_rules! componentwise {
    ($tr:ident, $f:ident, $tra:ident, $fa:ident, $op:tt) => {
        impl $tr for Rgb {
            type Output = Rgb;
            fn $f(self, o: Rgb) -> Rgb {
                self.zip_map(o, |a, b| a $op b)
            }
        }
        impl $tra for Rgb {
            fn $fa(&mut self, o: Rgb) {
                *self = *self $op o;
            }
        }
    };
}
componentwise!(Add, add, AddAssign, add_assign, +);
componentwise!(Sub, sub, SubAssign, sub_assign, -);
componentwise!(Mul, mul, MulAssign, mul_assign, *);
componentwise!(Div, div, DivAssign, div_assign, /);

impl Mul<f64> for Rgb {
    type Output = Rgb;
    fn mul(self, s: f64) -> Rgb {
        self.map(|a| a * s)
    }
}

impl Mul<Rgb> for f64 {
    type Output = Rgb;
    fn mul(self, v: Rgb) -> Rgb {
        v * self
    }
}

impl MulAssign<f64> for Rgb {
    fn mul_assign(&mut self, s: f64) {
        *self = *self * s;
    }
}

impl Div<f64> for Rgb {
    type Output = Rgb;
    fn div(self, s: f64) -> Rgb {
        self.map(|a| a / s)
    }
}

impl DivAssign<f64> for Rgb {
    fn div_assign(&mut self, s: f64) {
        *self = *self / s;
    }
}

impl std::iter::Sum for Rgb {
    fn sum<I: Iterator<Item = Rgb>>(iter: I) -> Rgb {
        iter.fold(Rgb::ZERO, |a, b| a + b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arithmetic_is_componentwise() {
        let a = Rgb::new(1.0, 2.0, 4.0);
        let b = Rgb::new(0.5, 0.25, 2.0);
        assert_eq!(a + b, Rgb::new(1.5, 2.25, 6.0));
        assert_eq!(a - b, Rgb::new(0.5, 1.75, 2.0));
        assert_eq!(a * b, Rgb::new(0.5, 0.5, 8.0));
        assert_eq!(a / b, Rgb::new(2.0, 8.0, 2.0));
        assert_eq!(2.0 * a, Rgb::new(2.0, 4.0, 8.0));
        assert_eq!(a / 2.0, Rgb::new(0.5, 1.0, 2.0));
        assert_eq!([a, b].into_iter().sum::<Rgb>(), a + b);
        assert_eq!(a.max_channel(), 4.0);
        assert_eq!(b.min_channel(), 0.25);
        assert!((Rgb::ONE.luminance() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn serialises_as_a_plain_array() {
        let a = Rgb::new(0.25, 0.5, 1.0);
        assert_eq!(serde_json::to_string(&a).unwrap(), "[0.25,0.5,1.0]");
        let back: Rgb = serde_json::from_str("[0.25,0.5,1.0]").unwrap();
        assert_eq!(back, a);
    }
}
