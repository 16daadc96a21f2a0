//! Workspace-level tests live in `tests/tests/`; they share no helpers beyond the crates they test.
