//! What an identification hands back: a scenario snippet that the model-based laws use
//! directly, and a Markdown report (parameters with standard errors, identifiability, the
//! cross-validation, the settings that produced them).

pub use crate::digits::significant;
use serde::Serialize;

use crate::identify::{FitStats, FrictionModel, Identification, Settings};
use crate::signals::Preprocessing;

/// Known values to compare the estimates with, e.g. the simulated plant's equivalent
/// parameters (`pkm_model::Plant::equivalent_theta`) when the log comes from `pkm simulate`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// What the values are.
    pub label: String,
    /// Θ = (m_p, I_p, I_a, m_a_r_Ga).
    pub theta: [f64; 4],
    /// Viscous coefficient per joint (N·m·s/rad).
    pub viscous: Vec<f64>,
    /// Coulomb level per joint (N·m).
    pub coulomb: Vec<f64>,
}

impl Comparison {
    /// The value of an unknown by name (`m_p`, …, `f_v2`, `f_c3`).
    pub fn value(&self, name: &str) -> Option<f64> {
        if let Some(j) = pkm_model::PARAM_NAMES.iter().position(|n| *n == name) {
            return Some(self.theta[j]);
        }
        let joint = |rest: &str| rest.parse::<usize>().ok().filter(|i| *i >= 1).map(|i| i - 1);
        if let Some(i) = name.strip_prefix("f_v").and_then(joint) {
            return self.viscous.get(i).copied();
        }
        if let Some(i) = name.strip_prefix("f_c").and_then(joint) {
            return self.coulomb.get(i).copied();
        }
        None
    }
}

/// Where the identification's inputs came from, for the report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReportContext {
    /// The log file.
    pub log: String,
    /// The robot's name.
    pub robot: String,
    /// Samples in the log.
    pub log_samples: usize,
    /// The log's rate (Hz).
    pub log_rate_hz: f64,
    /// First and last time of the log (s).
    pub log_span: [f64; 2],
    /// Samples kept after trimming and decimation.
    pub kept_samples: usize,
    /// The decimation factor used.
    pub decimation: usize,
    /// The preprocessing settings.
    pub preprocessing: Preprocessing,
    /// The identification settings.
    pub settings: Settings,
    /// How the torque delay was chosen (one sentence).
    pub torque_delay_note: String,
    /// Known values to compare with (none for a real robot's log).
    pub comparisons: Vec<Comparison>,
}

/// `value − reference` relative to the reference (`+1.23 %`), or absolute with the unit when
/// the reference is zero.
pub fn deviation(value: f64, reference: f64, unit: &str) -> String {
    if reference == 0.0 {
        format!("{} {unit}", significant(value - reference, 2))
    } else {
        format!("{:+.2} %", 100.0 * (value - reference) / reference.abs())
    }
}

fn list(v: &[f64], digits: usize) -> String {
    format!(
        "[{}]",
        v.iter().map(|x| significant(*x, digits)).collect::<Vec<_>>().join(", ")
    )
}

/// The identified parameters as a scenario snippet: a `[controllers."TSM (identified)"]`
/// table with `controller = "tsm"` and `theta = [m_p, I_p, I_a, m_a_r_Ga]`, the figures
/// behind it as comments. Appended to a scenario file, it adds TSM with these parameters.
///
/// When Θ is not usable ([`Identification::usable`]: a non-physical entry, an undetected torque
/// offset) the snippet says so first and every line of it is a comment: appended to a
/// scenario it adds nothing, and asking for `TSM (identified)` fails instead of running a
/// law on a model no robot has.
pub fn snippet_toml(id: &Identification, ctx: &ReportContext) -> String {
    let body = snippet_body(id, ctx);
    if id.usable {
        return body;
    }
    let mut s = String::from(
        "# NOT USABLE: these parameters must not be given to a model-based law:
",
    );
    for why in &id.unusable_because {
        s.push_str(&format!(
            "#   - {why}
"
        ));
    }
    s.push_str(
        "# The snippet below is commented out; appended to a scenario it adds no controller.
#
",
    );
    for line in body.lines() {
        if line.starts_with('#') {
            s.push_str(line);
        } else {
            s.push_str("# ");
            s.push_str(line);
        }
        s.push('\n');
    }
    s
}

fn snippet_body(id: &Identification, ctx: &ReportContext) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "# Identified by `pkm identify` from {} (robot {}).\n",
        ctx.log, ctx.robot
    ));
    s.push_str(&format!(
        "# Condition number {:.1}; {}.\n",
        id.condition_number,
        match &id.validation {
            Some(v) => format!(
                "torque prediction RMSE on the held-out {:.0} % of the log {:.4} N·m ({:.2} % of the RMS torque)",
                100.0 * ctx.settings.holdout,
                v.rmse_all,
                v.relative_percent
            ),
            None => "no held-out samples".to_string(),
        }
    ));
    s.push_str("# Append to a scenario (`pkm scenario show NAME > FILE`, then this) to run TSM with these\n");
    s.push_str("# parameters; the same `theta` key sets the model of `computed-torque` and `augmented-pd`.\n#\n");
    s.push_str("# Θ (estimate ± standard error):\n");
    for e in id
        .estimates
        .iter()
        .filter(|e| !e.name.starts_with("f_") && !e.name.starts_with("tau0_"))
    {
        if e.identifiable() {
            s.push_str(&format!(
                "#   {:<9} = {} ± {} {}{}\n",
                e.name,
                significant(e.value, 6),
                significant(e.std_error, 2),
                e.unit,
                match &e.why_not {
                    Some(w) => format!(" (not determined: {w})"),
                    None => String::new(),
                }
            ));
        } else {
            s.push_str(&format!(
                "#   {:<9} = {} {} (not identifiable from this log: nominal along the undetermined direction)\n",
                e.name,
                significant(e.value, 6),
                e.unit
            ));
        }
    }
    if let Some(v) = &id.viscous {
        s.push_str(&format!(
            "# Actuator friction (not part of the nominal model TSM uses):\n#   viscous f_v = {} N·m·s/rad\n",
            list(v, 4)
        ));
    }
    if let Some(c) = &id.coulomb {
        s.push_str(&format!("#   Coulomb f_c = {} N·m\n", list(c, 4)));
    }
    if let Some(o) = &id.offsets {
        s.push_str(&format!(
            "# Torque offsets (the log's bias, not part of the model): tau0 = {} N·m\n",
            list(o, 4)
        ));
    }
    s.push_str("[controllers.\"TSM (identified)\"]\ncontroller = \"tsm\"\n");
    s.push_str(&format!("theta = {}\n", list(&id.theta, 6)));
    s
}

fn stats_row(name: &str, s: &FitStats) -> String {
    let per: Vec<String> = s.rmse.iter().map(|v| format!("{v:.4}")).collect();
    format!(
        "| {name} | {} | {:.2}–{:.2} | {} | {:.4} | {:.2} % |\n",
        s.samples,
        s.t_start,
        s.t_end,
        per.join(" | "),
        s.rmse_all,
        s.relative_percent
    )
}

/// The Markdown report; `figures` are `(title, file)` pairs to embed.
pub fn markdown(id: &Identification, ctx: &ReportContext, figures: &[(String, String)]) -> String {
    let n = id.dof;
    let mut s = format!("# pkm identify: {}\n\n", ctx.log);
    s.push_str(&format!(
        "Robot `{}`, {} joints. Log: {} samples at {} Hz, t = {} to {} s.\n\n",
        ctx.robot,
        n,
        ctx.log_samples,
        significant(ctx.log_rate_hz, 6),
        ctx.log_span[0],
        ctx.log_span[1]
    ));
    s.push_str(&signals_section(ctx));
    s.push_str(&parameters_section(id, ctx));
    s.push_str(&identifiability_section(id));
    s.push_str(&prediction_section(id));
    s.push_str("## What the model can and cannot represent\n\n");
    s.push_str("The identified model is the controllers' nominal model (docs/model.md §3) with friction. Its structure is fixed: the share ρ of the translating mass carried by plate part B, and the forearms as two point masses at their ends. A robot with another share (a payload on part A changes it) or with forearm rotational inertia is fitted by the Θ that best explains its torques; that Θ is what a model-based law can use, and it differs from the robot's physical \"equivalent\" parameters by a structural bias that no log removes.\n\n");
    if !figures.is_empty() {
        s.push_str("## Figures\n\n");
        for (title, file) in figures {
            s.push_str(&format!("### {title}\n\n![{title}]({file})\n\n"));
        }
    }
    s
}

/// How the signals were made: the filter, the derivatives, the torque's re-timing, the
/// samples kept, the friction model.
fn signals_section(ctx: &ReportContext) -> String {
    let p = &ctx.preprocessing;
    let mut s = String::new();
    s.push_str("## Signals\n\n");
    s.push_str(&format!(
        "- Zero-phase Butterworth low-pass (order {} forward and backward, order {} overall), cut-off {} Hz (gain ½ there), on positions and torques alike.\n",
        p.order,
        2 * p.order,
        p.cutoff_hz
    ));
    s.push_str("- q̇ and q̈ by central differences of the filtered positions at the log rate.\n");
    s.push_str(&format!(
        "- Torque re-timed by δ = {} ms: {}\n",
        significant(p.torque_delay_s * 1e3, 4),
        ctx.torque_delay_note
    ));
    s.push_str(&format!(
        "- {:.3} s dropped at each end, then every {}-th sample kept ({:.2} Hz): {} samples{}.\n",
        p.trim(),
        ctx.decimation,
        ctx.log_rate_hz / ctx.decimation as f64,
        ctx.kept_samples,
        p.window
            .map(|[a, b]| format!(" within [{a}, {b}] s"))
            .unwrap_or_default()
    ));
    s.push_str(&format!(
        "- Friction model: {}{}. The last {:.0} % of the samples are held out for the cross-validation.\n\n",
        match ctx.settings.friction {
            FrictionModel::None => "none".to_string(),
            FrictionModel::Viscous => "viscous f_v,i q̇_i per actuator".to_string(),
            FrictionModel::ViscousCoulomb => format!(
                "viscous + Coulomb f_v,i q̇_i + f_c,i tanh(q̇_i / {} rad/s) per actuator (the Coulomb regressor filtered like the torques)",
                p.coulomb_smoothing
            ),
        },
        if ctx.settings.offsets {
            "; a constant torque offset per joint identified too"
        } else {
            ""
        },
        100.0 * ctx.settings.holdout
    ));
    s
}

/// The estimates beside the nominal values (and the comparisons), with their verdicts.
fn parameters_section(id: &Identification, ctx: &ReportContext) -> String {
    let mut s = String::new();
    s.push_str("## Parameters\n\n");
    s.push_str(&format!(
        "\"Determined\" means: identifiable (the log's directions), excited (a parameter of Θ carries at least {} % of the torque at its nominal value; a joint's friction needs the joint moving faster than {} rad/s on at least {} % of the samples), a standard error at most {} % of the estimate, and a physical value.\n\n",
        100.0 * crate::identify::MIN_EXCITATION,
        crate::identify::MOVING_SPEED,
        100.0 * crate::identify::MIN_MOVING_SHARE,
        100.0 * crate::identify::MAX_RELATIVE_STD_ERROR
    ));
    s.push_str("| parameter | estimate | std. error | rel. | nominal |");
    for c in &ctx.comparisons {
        s.push_str(&format!(" {} | error |", pkm_model::markdown::cell(&c.label)));
    }
    s.push_str(" determined |\n|---|---|---|---|---|");
    s.push_str(&"---|---|".repeat(ctx.comparisons.len()));
    s.push_str("---|\n");
    for e in &id.estimates {
        let (se, rel) = if e.identifiable() {
            (
                significant(e.std_error, 2),
                format!("{:.2} %", e.relative_std_error_percent()),
            )
        } else {
            ("—".to_string(), "—".to_string())
        };
        s.push_str(&format!(
            "| {} | {} | {se} | {rel} | {} |",
            pkm_model::markdown::cell(&format!("{} [{}]", e.name, e.unit)),
            significant(e.value, 6),
            significant(e.prior, 6)
        ));
        for c in &ctx.comparisons {
            match c.value(&e.name) {
                Some(v) => s.push_str(&format!(
                    " {} | {} |",
                    significant(v, 6),
                    deviation(e.value, v, &e.unit)
                )),
                None => s.push_str(" — | — |"),
            }
        }
        s.push_str(&format!(
            " {} |\n",
            match &e.why_not {
                None => "yes".to_string(),
                Some(w) => format!("no: {w}"),
            }
        ));
    }
    s.push_str(&format!(
        "\nΘ for the model-based laws: `theta = {}` (see `identified.toml`).\n\n",
        list(&id.theta, 6)
    ));
    s
}

/// The regressor's condition, the undetermined directions and the warnings.
fn identifiability_section(id: &Identification) -> String {
    let mut s = String::new();
    s.push_str("## Identifiability\n\n");
    s.push_str(&format!(
        "Condition number of the weighted, column-normalized regressor: **{:.2}** ({} unknowns, {} determined; directions with a singular value ≤ {:e} × the largest count as undetermined and keep the nominal values).\n\nSingular values relative to the largest: {}.\n\n",
        id.condition_number,
        id.estimates.len(),
        id.rank,
        id.rank_tol,
        id.singular_values.iter().map(|v| format!("{v:.3e}")).collect::<Vec<_>>().join(", ")
    ));
    if id.unidentifiable.is_empty() {
        s.push_str("Every direction of parameter space is identifiable from this log (whether each estimate is determined is in the last column above).\n\n");
    } else {
        s.push_str("Not determined by this log (moving the parameters along these directions does not change the predicted torques):\n\n");
        for u in &id.unidentifiable {
            s.push_str(&format!(
                "- {} (relative singular value {:.1e})\n",
                u.describe(),
                u.ratio
            ));
        }
        s.push('\n');
    }
    if !id.usable {
        s.push_str("**Θ is not usable by a model-based law** (`identified.toml` is commented out):\n\n");
        for w in &id.unusable_because {
            s.push_str(&format!("- {w}\n"));
        }
        s.push('\n');
    }
    for w in id.offset_warnings() {
        s.push_str(&format!("Torque offset: {w}.\n\n"));
    }
    let warnings = id.physical_warnings();
    if !warnings.is_empty() {
        s.push_str("Estimates no physical robot has (the model's compromise for a robot it cannot represent, or a parameter the log hardly excites):\n\n");
        for w in &warnings {
            s.push_str(&format!("- {w}\n"));
        }
        s.push('\n');
    }
    let poor: Vec<String> = id
        .estimates
        .iter()
        .filter(|e| {
            e.identifiable() && e.relative_std_error_percent() > 100.0 * crate::identify::MAX_RELATIVE_STD_ERROR
        })
        .map(|e| format!("{} (± {:.0} %)", e.name, e.relative_std_error_percent()))
        .collect();
    if !poor.is_empty() {
        s.push_str(&format!(
            "Poorly determined (standard error above half the estimate; the log hardly excites them): {}.\n\n",
            poor.join(", ")
        ));
    }
    s
}

/// The torque prediction on the fitted and the held-out samples.
fn prediction_section(id: &Identification) -> String {
    let n = id.dof;
    let mut s = String::new();
    s.push_str("## Torque prediction\n\n");
    let head: Vec<String> = (1..=n).map(|i| format!("RMSE τ{i} [N·m]")).collect();
    s.push_str(&format!(
        "| samples | n | t [s] | {} | RMSE all [N·m] | relative |\n|---|---|---|{}---|---|\n",
        head.join(" | "),
        "---|".repeat(n)
    ));
    s.push_str(&stats_row("fitted (identified model)", &id.estimation));
    if let (Some(v), Some(vn)) = (&id.validation, &id.validation_nominal) {
        s.push_str(&stats_row("**held out (identified model)**", v));
        s.push_str(&stats_row("held out (nominal model)", vn));
    }
    s.push_str(&format!(
        "\nRMS torque per joint on the fitted samples: {} N·m. Residual standard deviation per joint (unweighted fit): {} N·m; the weighted fit scales each joint's rows by its inverse. Lag-one autocorrelation of the residuals: {:.2} (standard errors assume uncorrelated residuals; with r near 1 they are optimistic by about √((1+r)/(1−r)) = {:.1}).\n\n",
        list(&id.estimation.rms_torque, 4),
        list(&id.joint_residual_std, 3),
        id.residual_autocorrelation,
        ((1.0 + id.residual_autocorrelation) / (1.0 - id.residual_autocorrelation).max(1e-12)).sqrt()
    ));
    s
}

#[cfg(test)]
mod tests {
    use crate::digits::significant;

    #[test]
    fn significant_digits_in_plain_notation() {
        assert_eq!(significant(1.6591234, 6), "1.65912");
        assert_eq!(significant(2.00123456e-4, 6), "0.000200123");
        assert_eq!(significant(-0.0621, 3), "-0.0621");
        assert_eq!(significant(1234.5678, 3), "1235");
        assert_eq!(significant(0.0, 3), "0");
    }
}
