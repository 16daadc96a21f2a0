//! Simulated stages behind the HAL traits: the walking piezo (4 kHz) and the nanopositioner (20 kHz). Filled by later issues.
