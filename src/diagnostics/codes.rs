//! Every diagnostic code, with its severity and a one-line title. Each is documented in
//! `docs/diagnostics.md` and exercised by a spec under `tests/ui/` (both enforced by tests).

use super::Severity;
use serde::{Serialize, Serializer};

macro_rules! codes {
    ($($variant:ident = $code:literal, $sev:ident, $title:literal;)*) => {
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
        pub enum Code { $($variant,)* }

        impl Code {
            pub const ALL: &'static [Code] = &[$(Code::$variant,)*];
            /// The stable code, e.g. `E0101`.
            pub fn as_str(self) -> &'static str {
                match self { $(Code::$variant => $code,)* }
            }
            pub fn severity(self) -> Severity {
                match self { $(Code::$variant => Severity::$sev,)* }
            }
            pub fn title(self) -> &'static str {
                match self { $(Code::$variant => $title,)* }
            }
        }
    };
}

codes! {
    Syntax = "E0001", Error, "syntax error";
    UnknownUnit = "E0002", Error, "unknown unit";
    TooDeep = "E0003", Error, "brackets nested too deep";
    UnknownName = "E0101", Error, "unknown name";
    Duplicate = "E0102", Error, "duplicate definition";
    UnknownProperty = "E0103", Error, "unknown property";
    MissingProperty = "E0104", Error, "missing property";
    WrongValue = "E0105", Error, "wrong kind of value";
    WrongKindOfName = "E0106", Error, "name of the wrong kind";
    MissingItem = "E0107", Error, "missing item";
    WrongDimension = "E0201", Error, "wrong unit dimension";
    MissingUnit = "E0202", Error, "missing unit";
    EmptyRange = "E0301", Error, "empty range";
    OutOfBounds = "E0302", Error, "value out of physical bounds";
    FixedOutsideRange = "E0303", Error, "fixed value outside its range";
    Implausible = "W0304", Warning, "material constant outside what real materials have";
    UnusedParameter = "W0401", Warning, "parameter declared but never used";
    UndeclaredParameter = "E0402", Error, "parameter used but never declared";
    ParameterNotAllowed = "E0403", Error, "parameter not allowed here";
    FactoryOutside = "E0501", Error, "factory region outside every body";
    ContainerNotBelow = "E0502", Error, "container not below the outlet";
    MissingInteraction = "E0503", Error, "interaction not given for a pair that meets";
    ContactModel = "E0504", Error, "invalid contact model";
    EffectNotEnabled = "W0505", Warning, "property needs an effect the contact model lacks";
    UnusedInteraction = "W0506", Warning, "interaction for materials that never meet";
    PileTooSmall = "W0507", Warning, "pile predicted too small to measure";
    OutletTooNarrow = "W0508", Warning, "outlet predicted to block or to empty too slowly";
    TimestepAboveRayleigh = "W0509", Warning, "time step above a safe fraction of the Rayleigh time step";
    CoarseGrainTooCoarse = "W0510", Warning, "coarse-graining too coarse for the test";
    JkrDashpot = "W0511", Warning, "JKR contacts too stiff and damped for the time step";
    PlackettBurman = "E0601", Error, "Plackett-Burman design cannot work";
    BoxBehnken = "E0602", Error, "response-surface design cannot work";
    OptimiseTarget = "E0603", Error, "optimisation target without a measurement";
    DesignStage = "E0604", Error, "invalid design stage";
    MeasureResponse = "E0701", Error, "measurement of an unknown test or response";
    MeasureCondition = "E0702", Error, "measurement at an unknown condition";
    FileNotFound = "E0801", Error, "file not found";
    MeasureFile = "E0802", Error, "malformed measurement file";
    SizeTable = "E0803", Error, "malformed size table";
    MeasureRowRepeated = "W0804", Warning, "measurement row repeated";
    MeasureConflict = "E0805", Error, "two values for one measurement";
    LiggghtsNoJkr = "E0901", Error, "LIGGGHTS has no JKR cohesion";
    LiggghtsUnsupported = "E0902", Error, "feature the LIGGGHTS backend cannot translate";
}

impl Serialize for Code {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl std::fmt::Display for Code {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
