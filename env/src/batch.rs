//! N independent worlds stepped in parallel (rayon over worlds, on an own
//! thread pool; never rapier's `parallel` feature, which hangs when several
//! worlds step concurrently under rayon, see DESIGN.md).
//!
//! Determinism: every world steps on one thread at a time and worlds share
//! nothing, so results are identical for any thread count and any batch
//! size; env `i` uses seed `base_seed + i` (wrapping).
//!
//! Fast reset: a built scenario (settled pile + target) is cached by seed;
//! resetting to a seed seen before clones the cached settled state instead
//! of dropping and settling the pile again. Building is deterministic, so
//! the cache never changes a result, only the time it takes.

use crate::config::CellConfig;
use crate::error::{TpError, TpResult};
use crate::scenario::{build_scenario, Scenario, ScenarioConfig};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// Run `f(i, &mut envs[i])` for every env on `pool`, in parallel over envs.
pub fn par_each<E: Send>(
    pool: &rayon::ThreadPool,
    envs: &mut [E],
    f: impl Fn(usize, &mut E) + Sync + Send,
) {
    pool.install(|| envs.par_iter_mut().enumerate().for_each(|(i, e)| f(i, e)));
}

/// Build a thread pool of `num_threads` (>= 1) workers.
pub fn thread_pool(num_threads: usize) -> TpResult<rayon::ThreadPool> {
    if num_threads == 0 || num_threads > 1024 {
        return Err(TpError::config("num_threads", num_threads, "[1, 1024]"));
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(num_threads)
        .thread_name(|i| format!("tightpack-batch-{i}"))
        .build()
        .map_err(|e| TpError::Io(format!("cannot start the thread pool: {e}")))
}

/// Most cached scenarios kept per batch (the oldest seeds are dropped
/// first).
const CACHE_CAP: usize = 256;

/// A batch of N independent scenario worlds.
pub struct BatchSim {
    cell: CellConfig,
    scenario: ScenarioConfig,
    base_seed: u64,
    pool: rayon::ThreadPool,
    envs: Vec<Scenario>,
    cache: BTreeMap<u64, Scenario>,
    cache_order: Vec<u64>,
}

impl BatchSim {
    /// `num_envs` worlds of scenario `sc` in `cell`, env `i` built with seed
    /// `base_seed + i`, stepped on `num_threads` threads.
    pub fn new(
        cell: &CellConfig,
        sc: &ScenarioConfig,
        num_envs: usize,
        base_seed: u64,
        num_threads: usize,
    ) -> TpResult<Self> {
        if num_envs == 0 || num_envs > 65536 {
            return Err(TpError::config("num_envs", num_envs, "[1, 65536]"));
        }
        cell.validate()?;
        sc.validate()?;
        let pool = thread_pool(num_threads)?;
        let seeds: Vec<u64> = (0..num_envs)
            .map(|i| crate::seeds::batch_seed(base_seed, i))
            .collect();
        let built: Vec<TpResult<Scenario>> = pool.install(|| {
            seeds
                .par_iter()
                .map(|&s| build_scenario(cell, sc, s))
                .collect()
        });
        let envs = built.into_iter().collect::<TpResult<Vec<_>>>()?;
        let mut b = Self {
            cell: cell.clone(),
            scenario: sc.clone(),
            base_seed,
            pool,
            envs,
            cache: BTreeMap::new(),
            cache_order: Vec::new(),
        };
        for i in 0..num_envs {
            let s = b.envs[i].clone();
            b.remember(s);
        }
        Ok(b)
    }

    fn remember(&mut self, s: Scenario) {
        if self.cache.contains_key(&s.seed) {
            return;
        }
        if self.cache_order.len() >= CACHE_CAP {
            let old = self.cache_order.remove(0);
            self.cache.remove(&old);
        }
        self.cache_order.push(s.seed);
        self.cache.insert(s.seed, s);
    }

    /// Number of envs.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Always false (a batch has at least one env).
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// The default seed of env `i`: `base_seed + i`.
    pub fn seed_of(&self, i: usize) -> u64 {
        crate::seeds::batch_seed(self.base_seed, i)
    }

    /// Env `i` (world, target, seed).
    pub fn env(&self, i: usize) -> TpResult<&Scenario> {
        self.envs
            .get(i)
            .ok_or_else(|| TpError::NotFound(format!("env {i} of {}", self.envs.len())))
    }

    /// Env `i`, mutable (to command its tool).
    pub fn env_mut(&mut self, i: usize) -> TpResult<&mut Scenario> {
        let n = self.envs.len();
        self.envs
            .get_mut(i)
            .ok_or_else(|| TpError::NotFound(format!("env {i} of {n}")))
    }

    /// All envs, mutable (for [`par_each`] with [`Self::pool`]).
    pub fn envs_mut(&mut self) -> &mut [Scenario] {
        &mut self.envs
    }

    /// The batch's thread pool.
    pub fn pool(&self) -> &rayon::ThreadPool {
        &self.pool
    }

    /// Reset env `i` to its default seed `base_seed + i`.
    pub fn reset(&mut self, i: usize) -> TpResult<()> {
        let seed = self.seed_of(i);
        self.reset_with_seed(i, seed)
    }

    /// Reset env `i` to the scenario of `seed` (from the cache when that seed
    /// was built before; bit-identical either way).
    pub fn reset_with_seed(&mut self, i: usize, seed: u64) -> TpResult<()> {
        if i >= self.envs.len() {
            return Err(TpError::NotFound(format!("env {i} of {}", self.envs.len())));
        }
        let s = match self.cache.get(&seed) {
            Some(s) => s.clone(),
            None => {
                let s = build_scenario(&self.cell, &self.scenario, seed)?;
                self.remember(s.clone());
                s
            }
        };
        self.envs[i] = s;
        Ok(())
    }

    /// Step every world once, in parallel.
    pub fn step_all(&mut self) {
        par_each(&self.pool, &mut self.envs, |_, e| e.world.step());
    }

    /// Step every world `n` times (each world runs its `n` steps on one
    /// worker, no barrier between steps).
    pub fn step_all_n(&mut self, n: u64) {
        par_each(&self.pool, &mut self.envs, |_, e| e.world.step_n(n));
    }

    /// State hash of every world.
    pub fn state_hashes(&self) -> Vec<u64> {
        self.envs.iter().map(|e| e.world.state_hash()).collect()
    }
}
