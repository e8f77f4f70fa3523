use neumann::*;
fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(4000);
    let rays: usize = std::env::args()
        .nth(2)
        .map(|s| s.parse().unwrap())
        .unwrap_or(64);
    let boost: usize = std::env::args()
        .nth(3)
        .map(|s| s.parse().unwrap())
        .unwrap_or(16);
    let s = scene::load_scene("cornell", &[], false).unwrap();
    let p = patches::discretise(&s, patches::Discretisation::Count(n)).unwrap();
    let mut cfg = operator::OperatorConfig::default();
    cfg.visibility.rays = rays;
    cfg.visibility.emitter_boost = boost;
    for _ in 0..3 {
        let (_, st) = operator::assemble_transport(&s, &p, &cfg, false);
        println!(
            "{} patches rays {rays} boost {boost}: {:.2} s, {} segments",
            p.len(),
            st.seconds,
            st.segments
        );
    }
}
