use neumann::*;
fn terms(s: &scene::Scene, p: &patches::PatchSet, rays: usize, boost: usize) -> Vec<Vec<[f64; 3]>> {
    let mut cfg = operator::OperatorConfig::default();
    cfg.visibility.rays = rays;
    cfg.visibility.emitter_boost = boost;
    let (t, _) = operator::assemble_transport(s, p, &cfg, false);
    let op = operator::Operator::new(t, p);
    let le: Vec<[f64; 3]> = p.patches.iter().map(|q| q.emission).collect();
    solve::bounce_terms(&op, &le, 3)
}
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(1000);
    let s = scene::load_scene("cornell", &[], false).unwrap();
    let p = patches::discretise(&s, patches::Discretisation::Count(n)).unwrap();
    let area: Vec<f64> = p.patches.iter().map(|q| q.area).collect();
    let r = terms(&s, &p, 4096, 16);
    for (rays, boost) in [(32, 32), (64, 16), (128, 8)] {
        let t = terms(&s, &p, rays, boost);
        let errs: Vec<String> = (1..=3)
            .map(|k| {
                let d: Vec<[f64; 3]> = t[k]
                    .iter()
                    .zip(&r[k])
                    .map(|(a, b)| [a[0] - b[0], a[1] - b[1], a[2] - b[2]])
                    .collect();
                format!(
                    "k{k} {:.2e}",
                    run::area_norm(&area, &d) / run::area_norm(&area, &r[k])
                )
            })
            .collect();
        println!("rays {rays} boost {boost}: {}", errs.join("  "));
    }
}
