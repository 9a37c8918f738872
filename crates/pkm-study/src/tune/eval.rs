//! Evaluating candidates: each candidate's runs in parallel, the cost with its penalties,
//! the run budget, and the log of every evaluation.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use argmin::core::CostFunction;
use indicatif::ProgressBar;
use rayon::prelude::*;

use super::problem::*;
use super::spec::*;
use crate::columns::{Columns, Record};
use crate::exec::{AnyPrep, SharedTable};
use crate::fmt::sig4;

pub(super) struct Ctx<'a, 'b> {
    pub(super) t: &'b Tuning<'a>,
    pub(super) tables: &'b HashMap<String, SharedTable>,
    pub(super) pool: &'b rayon::ThreadPool,
    pub(super) stop: Option<&'b AtomicBool>,
    pub(super) log: Mutex<Vec<Evaluation>>,
    pub(super) cache: Mutex<HashMap<Vec<u64>, f64>>,
    pub(super) runs_done: AtomicU64,
    pub(super) pb: &'b ProgressBar,
    pub(super) j0: Mutex<Option<f64>>,
    pub(super) out_of_budget: AtomicBool,
}

/// Why an evaluation did not happen.
#[derive(Debug)]
pub(super) enum Skip {
    Interrupted,
    Budget,
}

impl Ctx<'_, '_> {
    pub(super) fn j0(&self) -> f64 {
        self.j0.lock().unwrap_or_else(|p| p.into_inner()).unwrap_or(1.0)
    }

    /// The cost of a point of the unit box (cached by the gains it maps to).
    pub(super) fn cost_of(&self, u: &[f64], source: &'static str) -> Result<f64, Skip> {
        let g = self.t.gains_of(u);
        let key: Vec<u64> = g.iter().map(|x| x.to_bits()).collect();
        let outside: f64 = u.iter().map(|x| (x - x.clamp(0.0, 1.0)).powi(2)).sum::<f64>().sqrt();
        let cached = self.cache.lock().unwrap_or_else(|p| p.into_inner()).get(&key).copied();
        let c = match cached {
            Some(c) => c,
            None => {
                let e = self.evaluate(&g, source)?;
                e.cost
            }
        };
        Ok(if outside > 0.0 && c < FAIL_COST {
            c + 10.0 * self.j0().abs().max(c.abs()) * outside
        } else {
            c
        })
    }

    pub(super) fn evaluate_many(&self, us: &[Vec<f64>], source: &'static str) -> Vec<Result<Evaluation, Skip>> {
        self.pool.install(|| {
            us.par_iter()
                .map(|u| self.evaluate(&self.t.gains_of(u), source))
                .collect()
        })
    }

    /// Runs every point with `gains`, in parallel.
    pub(super) fn evaluate(&self, gains: &[f64], source: &'static str) -> Result<Evaluation, Skip> {
        let npts = self.t.runs.len() as u64;
        if self.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            return Err(Skip::Interrupted);
        }
        let before = self.runs_done.fetch_add(npts, Ordering::Relaxed);
        if before + npts > self.t.spec.budget as u64 {
            self.runs_done.fetch_sub(npts, Ordering::Relaxed);
            self.out_of_budget.store(true, Ordering::Relaxed);
            return Err(Skip::Budget);
        }
        let dof = self.t.study.dof;
        let recs: Vec<Result<Record, String>> = self.pool.install(|| {
            self.t
                .runs
                .par_iter()
                .map(|&ri| {
                    let sc = self.t.scenario(ri, gains).map_err(|e| e.to_string())?;
                    let p = AnyPrep::prepare(&sc, self.tables.get(&pkm_sim::run::reference_key(&sc)))
                        .map_err(|e| crate::exec::unlocated(&e))?;
                    let r = p
                        .run(&self.t.label, None, &|_| {}, self.stop)
                        .map_err(|e| e.to_string())?;
                    Ok(crate::results::record(&r, dof))
                })
                .collect()
        });
        self.pb.inc(npts);
        if recs
            .iter()
            .any(|r| r.as_ref().is_ok_and(|r| !crate::results::is_final(r)))
        {
            return Err(Skip::Interrupted);
        }
        let cols = Columns::new(dof);
        let width = crate::columns::result_columns(dof).len();
        let recs: Vec<Record> = recs
            .into_iter()
            .map(|r| {
                r.unwrap_or_else(|e| {
                    // a candidate the simulator refuses (gains out of a law's range): not a result
                    let mut rec = vec![String::new(); width];
                    rec[0] = self.t.label.clone();
                    rec[2] = "refused".into();
                    rec[3] = e;
                    rec
                })
            })
            .collect();
        let mut failed = Vec::new();
        let mut per_point: Vec<Option<f64>> = Vec::new();
        for (k, rec) in recs.iter().enumerate() {
            let st = cols.text(rec, "status");
            if st != "completed" {
                let point = self.t.study.runs[self.t.runs[k]].points[0];
                failed.push((point, cols.text(rec, "status_detail").to_string()));
                per_point.push(None);
                continue;
            }
            let v: Option<f64> = self.t.terms.iter().map(|(m, w)| cols.num(rec, m).map(|x| w * x)).sum();
            per_point.push(v);
        }
        let objective = if per_point.iter().all(|v| v.is_some()) {
            let v: Vec<f64> = per_point.iter().flatten().copied().collect();
            Some(match self.t.spec.aggregate {
                Aggregate::Mean => v.iter().sum::<f64>() / v.len() as f64,
                Aggregate::Worst => v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            })
        } else {
            None
        };
        let (constraints, cost) = self.constraints_and_cost(&recs, objective);
        let mut log = self.log.lock().unwrap_or_else(|p| p.into_inner());
        let e = Evaluation {
            index: log.len(),
            source,
            gains: gains.to_vec(),
            objective,
            constraints,
            cost,
            failed,
            records: recs,
        };
        log.push(e.clone());
        let best = log
            .iter()
            .filter(|e| e.cost < FAIL_COST)
            .map(|e| e.cost)
            .fold(f64::INFINITY, f64::min);
        drop(log);
        self.cache
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .insert(gains.iter().map(|x| x.to_bits()).collect(), cost);
        if best.is_finite() {
            self.pb.set_message(format!("best {}", sig4(best)));
        }
        Ok(e)
    }
    /// The worst value of each constraint's metric over the points (`None` if a point has
    /// none), and the cost: the objective plus a penalty of 100 |J_0| per unit of relative
    /// violation ([`FAIL_COST`] without an objective).
    fn constraints_and_cost(&self, recs: &[Record], objective: Option<f64>) -> (Vec<Option<f64>>, f64) {
        let cols = Columns::new(self.t.study.dof);
        let constraints: Vec<Option<f64>> = self
            .t
            .spec
            .constraint
            .iter()
            .map(|c| {
                let v: Vec<Option<f64>> = recs.iter().map(|r| cols.num(r, &c.metric)).collect();
                if v.iter().all(|x| x.is_some()) {
                    Some(v.iter().flatten().copied().fold(f64::NEG_INFINITY, f64::max))
                } else {
                    None
                }
            })
            .collect();
        let cost = match objective {
            Some(j) => {
                let j0 = self.j0.lock().unwrap_or_else(|p| p.into_inner()).unwrap_or(j);
                let viol: f64 = self
                    .t
                    .spec
                    .constraint
                    .iter()
                    .zip(&constraints)
                    .map(|(c, v)| match v {
                        Some(v) if c.max != 0.0 => (v / c.max - 1.0).max(0.0),
                        Some(v) => v.max(0.0),
                        None => 1.0,
                    })
                    .sum();
                j + 100.0 * j0.abs().max(1e-300) * viol
            }
            None => FAIL_COST,
        };
        (constraints, cost)
    }
}

impl CostFunction for &Ctx<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Self::Param) -> Result<Self::Output, argmin::core::Error> {
        self.cost_of(u, "nelder-mead")
            .map_err(|s| argmin::core::Error::msg(format!("{s:?}")))
    }
}
