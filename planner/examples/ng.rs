use planner::*;
fn main() {
    let f = std::env::args().nth(1).unwrap(); let name = std::env::args().nth(2).unwrap();
    let eps = scenarios::commonroad::load(std::path::Path::new(&f)).unwrap();
    let (i, ep) = eps.iter().enumerate().find(|(_, e)| e.name.ends_with(&name)).unwrap();
    let pl = Planner::new(PlannerConfig::default()).unwrap();
    let p = pl.plan(&ep.snapshot, &Weights::hand_set()).unwrap();
    println!("index {i} {:?} overlap {:?}", p.id, &p.sub_costs[0..6]);
    let o = ep.snapshot.ego; println!("ego {o:?} lane {} nlanes {}", ep.snapshot.ego_lane, ep.snapshot.lanes.len());
    for (k, ob) in ep.snapshot.obstacles.as_slice().iter().enumerate().take(6) { let s = ob.modes.as_slice()[0].states.as_slice(); println!("ob{k} id {} at {:.1},{:.1} v {:.1} len {} n {}", ob.id, s[0].x, s[0].y, s[0].v, ob.length, s.len()); }
}
