//! `modelDescription.xml` (FMI 3.0), written from the same variable table as the instance
//! uses ([`FmuSpec::variables`]).

use std::fmt::Write;

use crate::spec::{Causality, FmuSpec, Var, UNITS};

/// XML-escapes text for an attribute value.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c if (c as u32) < 0x20 => out.push(' '),
            c => out.push(c),
        }
    }
    out
}

/// A float as the XML schema's `xs:double` reads it back exactly (shortest round trip).
fn num(x: f64) -> String {
    let s = format!("{x:?}");
    s.replace("inf", "INF")
}

/// The model description of `spec` with variables `vars`.
pub fn model_description(spec: &FmuSpec, vars: &[Var], steps: usize) -> String {
    let ts = spec.ts();
    let mut x = String::new();
    let _ = writeln!(x, r#"<?xml version="1.0" encoding="UTF-8"?>"#);
    let description = match &spec.kind {
        crate::spec::FmuKind::Controller { label } => format!(
            "{label} of scenario {}: the reference trajectory, the velocity filter and the control law; \
             measured joints in, joint torques out, one control period per step",
            spec.scenario.name
        ),
        crate::spec::FmuKind::Plant => format!(
            "the simulated robot of scenario {}: plant, sensors (quantized encoders, filtered velocities) \
             and actuators (saturation, delay); joint torques in, measured joints, true joints and pose out",
            spec.scenario.name
        ),
    };
    let _ = writeln!(
        x,
        r#"<fmiModelDescription fmiVersion="3.0" modelName="{}" instantiationToken="{}" description="{}" generationTool="pkm {}" variableNamingConvention="flat">"#,
        escape(&spec.model_name()),
        escape(&spec.token()),
        escape(&description),
        env!("CARGO_PKG_VERSION"),
    );
    let _ = writeln!(
        x,
        r#"  <CoSimulation modelIdentifier="{}" canHandleVariableCommunicationStepSize="false" fixedInternalStepSize="{}" canBeInstantiatedOnlyOncePerProcess="false" canGetAndSetFMUState="false" canSerializeFMUState="false" providesDirectionalDerivatives="false" providesAdjointDerivatives="false" providesIntermediateUpdate="false" canReturnEarlyAfterIntermediateUpdate="false" hasEventMode="false"/>"#,
        spec.model_identifier(),
        num(ts)
    );
    let _ = writeln!(x, "  <UnitDefinitions>");
    for (name, [kg, m, s, rad]) in UNITS {
        let mut base = String::new();
        for (k, e) in [("kg", kg), ("m", m), ("s", s), ("rad", rad)] {
            if e != 0 {
                let _ = write!(base, r#" {k}="{e}""#);
            }
        }
        let _ = writeln!(x, r#"    <Unit name="{}"><BaseUnit{base}/></Unit>"#, escape(name));
    }
    let _ = writeln!(x, "  </UnitDefinitions>");
    let _ = writeln!(x, "  <LogCategories>");
    let _ = writeln!(
        x,
        r#"    <Category name="logStatusError" description="calls that failed, with why"/>"#
    );
    let _ = writeln!(
        x,
        r#"    <Category name="logEvents" description="initialization and termination"/>"#
    );
    let _ = writeln!(x, "  </LogCategories>");
    let _ = writeln!(
        x,
        r#"  <DefaultExperiment startTime="0.0" stopTime="{}" stepSize="{}"/>"#,
        num(steps as f64 * ts),
        num(ts)
    );
    let _ = writeln!(x, "  <ModelVariables>");
    for v in vars {
        let mut a = format!(
            r#"name="{}" valueReference="{}" causality="{}" variability="{}""#,
            escape(&v.name),
            v.vr,
            v.causality.as_str(),
            v.variability
        );
        if v.causality == Causality::Output {
            a.push_str(if v.exact {
                r#" initial="exact""#
            } else {
                r#" initial="calculated""#
            });
        }
        if v.causality != Causality::Independent && v.exact {
            let _ = write!(a, r#" start="{}""#, num(v.start));
        }
        if let Some(u) = v.unit {
            let _ = write!(a, r#" unit="{}""#, escape(u));
        }
        let _ = write!(a, r#" description="{}""#, escape(&v.description));
        let _ = writeln!(x, "    <Float64 {a}/>");
    }
    let _ = writeln!(x, "  </ModelVariables>");
    let _ = writeln!(x, "  <ModelStructure>");
    for v in vars.iter().filter(|v| v.causality == Causality::Output) {
        let _ = writeln!(x, r#"    <Output valueReference="{}"/>"#, v.vr);
    }
    for v in vars.iter().filter(|v| v.causality == Causality::Output && !v.exact) {
        let _ = writeln!(x, r#"    <InitialUnknown valueReference="{}"/>"#, v.vr);
    }
    let _ = writeln!(x, "  </ModelStructure>");
    let _ = writeln!(x, "</fmiModelDescription>");
    x
}
