//! Device traits for piezod: encoder, capacitive sensor, piezo DAC, ticker. Filled by the HAL issue.
#![no_std]
