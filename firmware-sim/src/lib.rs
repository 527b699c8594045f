//! The decentralised executor of exported ISA policies. Nothing is implemented yet; see
//! `README.md` for what this crate will hold.
#![forbid(unsafe_code)]
