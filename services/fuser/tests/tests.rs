//! The fuser crate's integration tests, in one binary (it links once): every filter's
//! properties over random input, and the paper's simulations reproduced.

mod filter_properties;
mod keel_on_the_paper_simulations;
mod multirotor_drag_model;
mod paper_simulations;
mod sustained_motion;
