//! Surface scattering beyond diffuse: the BSDFs of Mitsuba 3's plugins,
//! with the formulas numbered in docs/bsdf.md, cited as (Bn). This first
//! part holds the building blocks: Fresnel equations and microfacet
//! distributions, in the local shading frame (normal +z).

pub mod fresnel;
pub mod microfacet;
