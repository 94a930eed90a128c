//! What the contact phase ([`super::contacts`]) and the physical response
//! ([`super::physical`]) of a step hand each other through the world's scratch: where an
//! incident is kept, what a car may run into, the contacts at the tick's end and the impulses
//! they took. Plain data, so that neither phase needs the other's file.

/// Where a contact's open incident is kept: a car pair, a car and an obstacle, a car's limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Slot {
    Pair(usize),
    Obstacle(usize),
    Limits(usize),
}

/// What car `i` may run into.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Other {
    Car(usize),
    Obstacle(usize),
    Edge(usize),
}

/// A contact of this tick that took an impulse: for the incident it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Push {
    pub slot: Slot,
    /// When it touched (fraction of the tick) and where.
    pub t: f64,
    pub point: [f64; 2],
    /// Sum of the impulses' magnitudes (N·s) and the largest normal closing speed (m/s).
    pub impulse: f64,
    pub closing: f64,
}

/// A contact at the tick's end poses.
#[derive(Debug, Clone, Copy)]
pub(super) struct Touch {
    pub i: usize,
    pub other: Other,
    /// Signed distance (m, negative: penetration), the contact point and the normal from
    /// the car towards the other.
    pub dist: f64,
    pub point: [f64; 2],
    pub normal: [f64; 2],
}
