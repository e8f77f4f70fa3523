//! e09_materials on its --quick setting: the science of where the light of
//! a mirror, of glass and of rough gold arrives in the bounce series.

#[path = "../experiments/e09_materials.rs"]
#[allow(dead_code)]
mod exp;

use neumann::experiment::ExperimentArgs;

#[test]
fn e09_specular_light_arrives_later_than_diffuse_light() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let args = ExperimentArgs::quick(tmp.path().to_path_buf());
    let s = exp::run(&args).expect("e09 runs");
    for g in &s.regions {
        let sum: f64 = g.share.iter().sum();
        assert!(
            (sum - 1.0).abs() < 1e-9,
            "{} {}: shares sum to {sum}",
            g.scene,
            g.region
        );
        assert!(
            g.pixels > 100,
            "{} {}: only {} pixels",
            g.scene,
            g.region,
            g.pixels
        );
    }
    let mean = |scene: &str, region: &str| s.region(scene, region).expect(region).mean_bounce;
    // A mirror passes on the walls' light one event later: its mean bounce
    // exceeds the coloured walls' by more than 0.4 (measured 2.81 against
    // 2.14 and 2.23; the white walls, 2.88, see the gold and the glass
    // themselves, so the comparison is with the coloured walls).
    let walls = mean("materials", "red").max(mean("materials", "green"));
    assert!(
        mean("materials", "silver") > walls + 0.4,
        "silver {} vs walls {walls}",
        mean("materials", "silver")
    );
    // Glass needs at least two refractions before it shows anything: most
    // of its light arrives beyond bounce 3 (measured 68%), and later than
    // the mirror's: mean bounce 4.69 against 2.81, then 4.58 against 3.68
    // once every sample got its own random stream (the wavefront render,
    // 2026-12-16). The mirror's 252 pixels × 64 spp see the glass, whose
    // rare long paths move their mean bounce by that much between streams;
    // the rendered expectation did not move (the glossy box's 16×16-pixel
    // block means per bounce 0–5, 32 seeds, old against new build: max |z|
    // 3.5 over 192 blocks and channels per bounce, image means within
    // 0.06%). Hence a margin of 0.5, not 1.
    let glass = s.region("materials", "glass").unwrap();
    assert!(
        glass.share_beyond_3 > 0.5,
        "glass beyond 3: {}",
        glass.share_beyond_3
    );
    assert!(
        glass.mean_bounce > mean("materials", "silver") + 0.5,
        "glass {} vs silver {}",
        glass.mean_bounce,
        mean("materials", "silver")
    );
    // Nothing specular sees the light directly in this view: bounce 0 of
    // glass, mirror and gold is 0 (their pixels see no emitter).
    for r in ["glass", "silver", "gold"] {
        assert_eq!(s.region("materials", r).unwrap().share[0], 0.0, "{r}");
    }
    // The whole image: the glossy box's light arrives later on average.
    assert!(mean("materials", "whole image") > mean("diffuse", "whole image") + 0.2);
}
