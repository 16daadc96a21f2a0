//! Helpers shared by the workspace-level tests in `tests/tests/`.

pub mod alloc_counter;
