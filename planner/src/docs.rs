//! Documentation generated from the [`SubCost`] enum, so the README cannot drift from the code.

use ipc_types::SubCost;

use crate::weights::default_weight;

/// The markdown table of all 30 sub-costs with their hand-set weights.
pub fn sub_cost_table() -> String {
    let mut s = String::from(
        "| # | name | family | per-step value | unit | paper | default weight |\n|---|---|---|---|---|---|---|\n",
    );
    for k in SubCost::ALL {
        s.push_str(&format!(
            "| {} | `{}` | {:?} | {} | {} | {} | {} |\n",
            k.index(),
            k.name(),
            k.family(),
            k.formula(),
            k.unit(),
            k.paper_section(),
            default_weight(k)
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn readme_holds_the_generated_table() {
        let readme = include_str!("../README.md");
        let table = super::sub_cost_table();
        assert!(readme.contains(&table), "planner/README.md is stale: paste `planner sub-costs` into it");
    }
}
