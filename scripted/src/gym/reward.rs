//! The reward terms the action abstractions share, computed from the
//! metrics: their [`weights`], the bounds of one step's reward
//! ([`reward_range`]), the ground-truth [`progress`] of the target
//! arrangement, the world's events counted ([`count_events`]) and failure
//! detection (objects lying outside both bins). These read ground truth,
//! which never reaches an observation (see [`super::observe`]).

use nalgebra::Point3;
use tightpack_env::arrangement::TargetArrangement;
use tightpack_env::metrics::{assign_slots, PlacedObject};
use tightpack_env::world::{SimEvent, SimWorld};

/// Reward weights (documented in `python/tightpack/envs.py` too).
pub mod weights {
    /// Per unit of mean clipped slot error removed (fraction of
    /// [`super::SLOT_ERROR_CAP_M`]).
    pub const SLOT_PROGRESS: f64 = 10.0;
    /// Once, when every slot is filled.
    pub const SUCCESS: f64 = 10.0;
    /// Per possible-damage contact.
    pub const DAMAGE: f64 = -1.0;
    /// Per object falling off the cup.
    pub const DROP: f64 = -0.5;
    /// Per object newly outside both bins (once, on the step it leaves).
    pub const FAILURE: f64 = -5.0;
}

/// Slot errors are clipped at this ADI (m) in the shaping potential.
pub const SLOT_ERROR_CAP_M: f64 = 0.2;

/// At most this many possible-damage contacts, and this many drops, count
/// in one step's reward (the info's episode statistics count every one):
/// a contact flickering around the threshold during a long primitive step
/// cannot dominate a return, and every reward lies inside the spec's
/// declared `reward_range`.
pub const MAX_COUNTED_EVENTS_PER_STEP: u64 = 10;

/// The number of damage contacts or drops `n` one step's reward counts.
pub fn counted_events(n: u64) -> f64 {
    n.min(MAX_COUNTED_EVENTS_PER_STEP) as f64
}

/// Bounds `[low, high]` of one step's reward for a task of `num_objects`:
/// the base terms at their extremes (slot progress at most ±
/// [`weights::SLOT_PROGRESS`], the mean clipped error lying in
/// `[0, SLOT_ERROR_CAP_M]`; success once; damage and drops at most
/// [`MAX_COUNTED_EVENTS_PER_STEP`] each; every object leaving both bins at
/// once), the time term `time_penalty` (<= 0), and `extra_low` /
/// `extra_high`: the sums of the id's own terms' extremes.
pub fn reward_range(
    num_objects: usize,
    time_penalty: f64,
    extra_low: f64,
    extra_high: f64,
) -> [f64; 2] {
    let k = MAX_COUNTED_EVENTS_PER_STEP as f64;
    let low = -weights::SLOT_PROGRESS
        + weights::DAMAGE * k
        + weights::DROP * k
        + weights::FAILURE * num_objects.max(1) as f64
        + time_penalty
        + extra_low;
    let high = weights::SLOT_PROGRESS + weights::SUCCESS + time_penalty.max(0.0) + extra_high;
    [low, high]
}

/// Ground-truth progress of the target arrangement.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Progress {
    /// Mean over slots of min(ADI of the assigned object, cap) (m).
    pub mean_clipped_error_m: f64,
    /// Slots with an object within the success tolerance.
    pub slots_filled: usize,
    /// Index of the first slot (placement order) not filled, if any.
    pub next_slot: Option<usize>,
}

/// Evaluate the arrangement (Hungarian assignment of objects to slots, ADI).
pub fn progress(world: &SimWorld, target: &TargetArrangement, tol_m: f64) -> Progress {
    let objects: Vec<PlacedObject> = (0..world.num_objects())
        .filter(|&i| world.attached() != Some(i))
        .map(|i| {
            let info = world.object_info(i);
            PlacedObject {
                catalog: info.catalog.clone(),
                size_m: info.size_m,
                pose: world.object_pose(i),
            }
        })
        .collect();
    let m = assign_slots(target, &objects);
    let ns = target.slots.len().max(1);
    let mut sum = 0.0;
    let mut filled = 0;
    let mut next = None;
    for (j, s) in m.iter().enumerate() {
        let e = s
            .map(|s| s.adi_m)
            .filter(|e| e.is_finite())
            .unwrap_or(SLOT_ERROR_CAP_M);
        sum += e.min(SLOT_ERROR_CAP_M);
        if e <= tol_m {
            filled += 1;
        } else if next.is_none() {
            next = Some(j);
        }
    }
    Progress {
        mean_clipped_error_m: sum / ns as f64,
        slots_filled: filled,
        next_slot: next,
    }
}

/// Events of a step, counted.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EventCounts {
    /// Possible-damage contacts.
    pub damage: u32,
    /// Objects that fell off the cup.
    pub drops: u32,
    /// Releases (suction off while holding).
    pub releases: u32,
    /// Attachments.
    pub attaches: u32,
}

/// Drain and count the world's events.
pub fn count_events(world: &mut SimWorld) -> EventCounts {
    let mut c = EventCounts::default();
    for e in world.drain_events() {
        match e {
            SimEvent::PossibleDamage { .. } => c.damage += 1,
            SimEvent::Detached { .. } => c.drops += 1,
            SimEvent::Released { .. } => c.releases += 1,
            SimEvent::Attached { .. } => c.attaches += 1,
        }
    }
    c
}

/// How many objects lie outside both bins ([`object_out_of_bins`]).
pub fn objects_out_of_bins(world: &SimWorld) -> usize {
    (0..world.num_objects())
        .filter(|&i| out_of_bins(world, i))
        .count()
}

/// The first object lying outside both bins (not held, below the rims,
/// centre outside every bin's outer footprint): lost to the task (its slot
/// can no longer be filled; the others still can, as the pipeline goes on).
pub fn object_out_of_bins(world: &SimWorld) -> Option<usize> {
    (0..world.num_objects()).find(|&i| out_of_bins(world, i))
}

fn out_of_bins(world: &SimWorld, i: usize) -> bool {
    let cfg = world.config();
    let inside = |p: &Point3<f64>, bin: &tightpack_env::config::BinConfig| {
        let local = bin.pose.pose().inverse_transform_point(p);
        let hx = 0.5 * bin.inner_size_m[0] + bin.wall_thickness_m;
        let hy = 0.5 * bin.inner_size_m[1] + bin.wall_thickness_m;
        local.x.abs() <= hx && local.y.abs() <= hy
    };
    let goals: Vec<_> = (0..cfg.num_goal_bins())
        .filter_map(|k| cfg.goal_bin_at(k))
        .collect();
    let rim = goals
        .iter()
        .fold(cfg.init_bin.wall_height_m, |r, b| r.min(b.wall_height_m));
    if world.attached() == Some(i) {
        return false;
    }
    let p = Point3::from(world.object_pose(i).translation.vector);
    if !p.coords.iter().all(|v| v.is_finite()) {
        return true;
    }
    p.z < rim && !inside(&p, &cfg.init_bin) && !goals.iter().any(|b| inside(&p, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_range_is_the_sum_of_the_terms_extremes() {
        // PackPlace-v0 on the default task: slot progress -10 .. 10, success
        // 10, damage and drops at most 10 each (-10, -5), 9 objects leaving
        // both bins (-45), time -0.01, pick_fail -0.5.
        let [lo, hi] = reward_range(9, -0.01, -0.5, 0.0);
        assert!(
            (lo - (-10.0 - 10.0 - 5.0 - 45.0 - 0.01 - 0.5)).abs() < 1e-12,
            "{lo}"
        );
        assert_eq!(hi, 20.0);
        // A term's count beyond the cap does not lower the reward further.
        assert_eq!(counted_events(3), 3.0);
        assert_eq!(counted_events(MAX_COUNTED_EVENTS_PER_STEP), 10.0);
        assert_eq!(counted_events(u64::MAX), 10.0);
        // The worst step the base terms allow is exactly the bound.
        let worst = -weights::SLOT_PROGRESS
            + weights::DAMAGE * counted_events(1_000)
            + weights::DROP * counted_events(1_000)
            + weights::FAILURE * 9.0
            - 0.01
            - 0.5;
        assert_eq!(worst, lo);
    }
}
