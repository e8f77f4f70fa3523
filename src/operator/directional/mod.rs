//! The directional backend of [`super::Operator`]: K = R∘T over
//! (patch, direction-bin) cells, for scenes with glossy, plastic, glass or
//! mirror surfaces (docs/directional.md, equations (D1)–(D9)).
//!
//! Input: the scene, its patches, the dense form factors of the diffuse
//! backend and a [`DirectionalConfig`]; output: a [`CellOperator`] holding
//! - T, sparse over cells: T[c][c'] = E[c][c'] / μ_c, where E is the
//!   étendue exchanged between in-cell c and out-cell c' (D4), symmetric for
//!   patch cells (reciprocity by construction, as the dense G = A F is);
//! - R, block-diagonal per patch: ρ for a diffuse cell, the material's
//!   bin-to-bin table ([`super::cells::BsdfTable`], (D3)) for binned cells,
//!   the averaged Fresnel reflectance for a mirror cell.
//!
//! Each patch pair's total étendue is exact where the dense path is exact
//! (front to front: π Aᵢ Fᵢⱼ from the dense T) or the
//! cast's own total (glass backs); the split of that total among
//! (bin, bin) comes from deterministic rays cast from the binned patches
//! (D6). A proportional fit (D7) then makes every binned cell's row sum
//! its measure times its side's closure while keeping every pair total,
//! so closed scenes conserve energy and diffuse entries stay the dense
//! operator's. Planar mirrors carry cells per receiving patch and
//! exchange with everything else through mirror-image form factors (D5),
//! exact (closed form) where the whole image is seen through the mirror
//! and nothing occludes either leg.
//!
//! Files: this one holds the configuration and the cell layout;
//! [`operator`] the sparse K over cells and its applications;
//! [`assembly`] the construction of T over cells, (D4)–(D7).

mod assembly;
mod operator;

pub use assembly::assemble_cells;
pub use operator::CellOperator;

use super::cells::{BsdfTable, CellKind};
use crate::bsdf::Frame;
use crate::patches::PatchSet;
use crate::radiance::Rgb;
use crate::scene::Scene;
use glam::DVec3;
use std::f64::consts::PI;

/// How the directional operator is built, recorded with each run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DirectionalConfig {
    /// Bins per hemisphere M for every binned material (a perfect square
    /// n², 1..=256), overriding the per-material rule of (D2); `None` keeps
    /// the rule (rough metal n = round(1/α) clamped to 2..=8, plastic and
    /// glass n = 4).
    pub bins: Option<usize>,
    /// Quadrature points per patch axis for the bin split of a pair (D6):
    /// q² points per patch, q⁴ point pairs; the split's error falls like
    /// 1/q; typical 2–8, default 4.
    pub points: usize,
    /// Midpoints per bin axis of the BSDF tables (D3); typical 2–8,
    /// default 4.
    pub table_points: usize,
    /// Rays per bin axis cast from each quadrature point of a binned patch
    /// (D6): r² per bin and point; typical 2–8, default 4.
    #[serde(default = "default_rays")]
    pub rays: usize,
}

fn default_rays() -> usize {
    4
}

impl Default for DirectionalConfig {
    fn default() -> Self {
        DirectionalConfig {
            bins: None,
            points: 4,
            table_points: 4,
            rays: default_rays(),
        }
    }
}

/// Who a cell belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum CellOwner {
    /// Bin `bin` of patch `patch` (bin 0 of a diffuse patch).
    Patch {
        /// Patch index.
        patch: u32,
        /// Bin index (0..M front, M..2M back for glass).
        bin: u32,
    },
    /// Radiance leaving mirror surface `surface` towards patch `target`.
    Mirror {
        /// Scene surface of the mirror.
        surface: u32,
        /// Receiving patch.
        target: u32,
    },
}

/// The cells of a scene and what each patch carries.
#[derive(Clone, Debug)]
pub struct CellLayout {
    /// Owner of each cell.
    pub owner: Vec<CellOwner>,
    /// Per patch: its kind.
    pub kind: Vec<CellKind>,
    /// Per patch: index of its first cell (patch cells are contiguous).
    pub first: Vec<u32>,
    /// Per patch: its shading frame (bins are in this frame).
    pub frame: Vec<Frame>,
    /// The binned materials' tables.
    pub tables: Vec<BsdfTable>,
    /// Per mirror surface (index in `mirrors`), per patch: its mirror cell.
    pub mirror_cell: Vec<Vec<Option<u32>>>,
    /// Scene surfaces that are mirrors.
    pub mirrors: Vec<u32>,
    /// Per cell: measure μ (projected solid angle × area).
    pub mu: Vec<f64>,
}

impl CellLayout {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.owner.len()
    }

    /// True when there are no cells.
    pub fn is_empty(&self) -> bool {
        self.owner.is_empty()
    }

    /// Cells of patch p (empty for a mirror patch).
    pub fn cells_of(&self, p: usize) -> std::ops::Range<usize> {
        let n = match self.kind[p] {
            CellKind::Diffuse => 1,
            CellKind::Binned { bins, .. } => bins.count(),
            CellKind::Mirror => 0,
        };
        let f = self.first[p] as usize;
        f..f + n
    }

    /// The cell of patch p that radiance leaving it in world direction `w`
    /// is in (`None`: the back of a one-sided patch, or a mirror patch).
    pub fn cell_towards(&self, p: usize, w: DVec3) -> Option<usize> {
        let l = self.frame[p].to_local(w);
        match self.kind[p] {
            CellKind::Diffuse => (l.z > 0.0).then_some(self.first[p] as usize),
            CellKind::Binned { bins, .. } => bins.bin_of(l).map(|b| self.first[p] as usize + b),
            CellKind::Mirror => None,
        }
    }

    /// Emission per cell: a patch's Le on its front cells, the mirror
    /// surface's Le on its mirror cells (constant radiance, (D1)).
    pub fn emission(&self, scene: &Scene, patches: &PatchSet) -> Vec<Rgb> {
        self.owner
            .iter()
            .map(|o| match *o {
                CellOwner::Patch { patch, bin } => {
                    let p = &patches.patches[patch as usize];
                    match self.kind[patch as usize] {
                        CellKind::Binned { bins, .. } if bin as usize >= bins.per_side() => {
                            Rgb::ZERO
                        }
                        _ => p.emission,
                    }
                }
                CellOwner::Mirror { surface, .. } => {
                    scene.material_of(crate::scene::SurfaceId(surface)).emission
                }
            })
            .collect()
    }

    /// The patch-averaged outgoing radiance of a cell vector: the front
    /// hemisphere's projected-measure average, (D8) — what the tracer's
    /// patch probe measures. A mirror patch gets its surface's average.
    pub fn patch_average(&self, patches: &PatchSet, x: &[Rgb]) -> Vec<Rgb> {
        let mut mirror_avg = vec![Rgb::ZERO; self.mirrors.len()];
        for (k, &s) in self.mirrors.iter().enumerate() {
            let area: f64 = patches
                .of_surface(crate::scene::SurfaceId(s))
                .map(|p| patches.patches[p].area)
                .sum();
            for c in self.mirror_cell[k].iter().flatten() {
                mirror_avg[k] += x[*c as usize] * (self.mu[*c as usize] / (PI * area));
            }
        }
        (0..self.kind.len())
            .map(|p| match self.kind[p] {
                CellKind::Diffuse => x[self.first[p] as usize],
                CellKind::Binned { bins, .. } => {
                    let f = self.first[p] as usize;
                    let m = bins.per_side();
                    x[f..f + m].iter().copied().sum::<Rgb>() * (1.0 / m as f64)
                }
                CellKind::Mirror => {
                    let s = patches.patches[p].surface.0;
                    let k = self
                        .mirrors
                        .iter()
                        .position(|&m| m == s)
                        .expect("a mirror surface");
                    mirror_avg[k]
                }
            })
            .collect()
    }

    /// How many cells mirrors own, for the JSON.
    pub fn mirror_cells(&self) -> usize {
        self.owner
            .iter()
            .filter(|o| matches!(o, CellOwner::Mirror { .. }))
            .count()
    }

    /// Bins per hemisphere of each binned material, for the JSON.
    pub fn bins_by_material(
        &self,
        scene: &Scene,
        patches: &PatchSet,
    ) -> std::collections::BTreeMap<String, usize> {
        let mut out = std::collections::BTreeMap::new();
        for (p, k) in self.kind.iter().enumerate() {
            if let CellKind::Binned { bins, .. } = k {
                let s = patches.patches[p].surface;
                out.insert(scene.material_of(s).name.clone(), bins.per_side());
            }
        }
        out
    }
}

/// Whether the patches carry only one cell each (the dense backend).
pub fn all_diffuse(scene: &Scene) -> bool {
    scene
        .surfaces
        .iter()
        .all(|s| scene.materials[s.material.0 as usize].is_diffuse())
}
