//! Sections of the wire contract, `shm-types/CONTRACT.md`, for the tests that check its
//! hand-written parts against the code.

/// The section of CONTRACT.md under the heading line `heading` (e.g. `"### Inputs"`), up to the
/// next heading of the same or a higher level. Panics naming the heading when there is none.
pub fn contract_section(heading: &str) -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../shm-types/CONTRACT.md");
    let doc = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let level = heading.chars().take_while(|c| *c == '#').count();
    let mut lines = doc.lines().skip_while(|l| *l != heading);
    assert!(lines.next().is_some(), "CONTRACT.md has no `{heading}`");
    let ends = |l: &str| {
        let hashes = l.chars().take_while(|c| *c == '#').count();
        (1..=level).contains(&hashes) && l[hashes..].starts_with(' ')
    };
    lines
        .take_while(|l| !ends(l))
        .flat_map(|l| [l, "\n"])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_section_ends_at_the_next_heading_of_its_level() {
        let inputs = contract_section("### Inputs");
        assert!(inputs.contains("| `XCAV_STACK` |"), "{inputs}");
        assert!(!inputs.contains("### Duties"), "{inputs}");
        let plant = contract_section("## The plant contract (for hardware)");
        assert!(plant.contains("### Duties") && !plant.contains("## Layout"));
    }
}
