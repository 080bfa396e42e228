use ipc_types::SubCost;
use planner::*;
fn main() {
    let name = std::env::args().nth(1).unwrap();
    let ep = scenarios::synthetic::family(&name, 0).unwrap();
    let pl = Planner::new(PlannerConfig::default()).unwrap();
    let pr = pl.prepare(&ep.snapshot).unwrap();
    let all = pr.all_costs();
    let w = Weights::hand_set();
    let mut rows: Vec<(f64, usize)> = (0..all.ids.len()).map(|i| (w.behaviour(all.ids[i].behaviour.index()).iter().zip(all.tensor(i)).map(|(a,b)|a*b).sum::<f64>(), i)).collect();
    rows.sort_by(|a,b| a.0.total_cmp(&b.0));
    let set = &pr.sets[0];
    let mut shown = 0;
    for (c, i) in rows {
        let id = all.ids[i];
        let lp = set.lat.params[id.lat as usize]; let lo = set.lon.params[id.lon as usize];
        let filt = std::env::args().nth(2).map(|f| f.parse::<f64>().unwrap());
        if let Some(f) = filt { if (lp.mid_offset - f).abs() > 1e-9 || lo.end_speed < 9.0 || lo.mid_speed < 9.0 { continue; } }
        let t = all.tensor(i);
        let mut parts: Vec<(f64, SubCost)> = SubCost::ALL.iter().map(|k| ((0..21).map(|b| t[k.index()*21+b]*w.get(0,k.index(),b)).sum::<f64>(), *k)).collect();
        parts.sort_by(|a,b| b.0.abs().total_cmp(&a.0.abs()));
        println!("{c:.1} feas={} {:?} lat {:?} lon {:?} :: {}", all.feasible[i], id.behaviour, lp, lo, parts.iter().take(6).map(|(v,k)| format!("{} {v:.1}", k.name())).collect::<Vec<_>>().join(", "));
        shown += 1; if shown > 5 { break; }
    }
}
