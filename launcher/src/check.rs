//! `xcav check [STACK]`: validate a stack as `xcav run` does before it starts anything, and
//! print it resolved (every default filled in) as TOML.

use std::path::{Path, PathBuf};

use anyhow::Result;

use crate::embedded::EmbeddedStack;
use crate::supervisor::{self, LaunchOptions};

/// `xcav check`.
#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// Stack file; default: the embedded leveling stack (the default of `xcav run`).
    pub stack: Option<PathBuf>,
}

/// Loads the stack and runs `xcav run`'s checks (the stack's fields, its machine file, the
/// controllers' models); returns the resolved stack as TOML, the text the processes are given.
pub fn resolved(a: &CheckArgs) -> Result<String> {
    let (stack, source) = supervisor::load(
        a.stack.as_deref(),
        EmbeddedStack::Leveling,
        &LaunchOptions::default(),
    )?;
    supervisor::preflight(&stack, Path::new(&source))?;
    Ok(stack.to_toml()?)
}

/// Prints the resolved stack to stdout.
pub fn run(a: CheckArgs) -> Result<()> {
    print!("{}", resolved(&a)?);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_stack_checks_and_its_resolution_reads_back_the_same() {
        let text = resolved(&CheckArgs { stack: None }).unwrap();
        let again = xcav_stack::Stack::from_toml(&text, "resolved", Path::new(".")).unwrap();
        assert_eq!(again.to_toml().unwrap(), text);
    }
}
