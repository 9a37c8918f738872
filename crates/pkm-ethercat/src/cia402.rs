//! The CiA 402 drive profile's state machine (IEC 61800-7-201): the statusword (0x6041)
//! decoded into a [`State`], the controlword (0x6040) decoded into a [`DriveCommand`], the
//! drive's transitions ([`State::on_command`], used by the virtual drives) and the master's
//! choice of controlword to reach a goal ([`controlword_toward`]). Pure code, no I/O.

/// Controlword bit 0: switch on.
pub const CW_SWITCH_ON: u16 = 1 << 0;
/// Controlword bit 1: enable voltage.
pub const CW_ENABLE_VOLTAGE: u16 = 1 << 1;
/// Controlword bit 2: quick stop (active low: 0 requests a quick stop).
pub const CW_QUICK_STOP: u16 = 1 << 2;
/// Controlword bit 3: enable operation.
pub const CW_ENABLE_OPERATION: u16 = 1 << 3;
/// Controlword bit 7: fault reset (on its rising edge).
pub const CW_FAULT_RESET: u16 = 1 << 7;

/// Controlword "shutdown" (→ ready to switch on).
pub const CW_SHUTDOWN: u16 = CW_QUICK_STOP | CW_ENABLE_VOLTAGE;
/// Controlword "switch on" (→ switched on); also "disable operation".
pub const CW_SWITCH_ON_CMD: u16 = CW_QUICK_STOP | CW_ENABLE_VOLTAGE | CW_SWITCH_ON;
/// Controlword "enable operation" (→ operation enabled).
pub const CW_ENABLE_OPERATION_CMD: u16 = CW_SWITCH_ON_CMD | CW_ENABLE_OPERATION;
/// Controlword "disable voltage" (→ switch on disabled).
pub const CW_DISABLE_VOLTAGE: u16 = 0;
/// Controlword "quick stop" (→ quick stop active from operation enabled).
pub const CW_QUICK_STOP_CMD: u16 = CW_ENABLE_VOLTAGE;

/// Statusword bit 0: ready to switch on.
pub const SW_READY_TO_SWITCH_ON: u16 = 1 << 0;
/// Statusword bit 1: switched on.
pub const SW_SWITCHED_ON: u16 = 1 << 1;
/// Statusword bit 2: operation enabled.
pub const SW_OPERATION_ENABLED: u16 = 1 << 2;
/// Statusword bit 3: fault.
pub const SW_FAULT: u16 = 1 << 3;
/// Statusword bit 4: voltage enabled.
pub const SW_VOLTAGE_ENABLED: u16 = 1 << 4;
/// Statusword bit 5: quick stop (active low: 0 while a quick stop is active).
pub const SW_QUICK_STOP: u16 = 1 << 5;
/// Statusword bit 6: switch on disabled.
pub const SW_SWITCH_ON_DISABLED: u16 = 1 << 6;
/// Statusword bit 7: warning.
pub const SW_WARNING: u16 = 1 << 7;

/// A CiA 402 drive state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum State {
    /// Not ready to switch on (the drive is initialising).
    NotReadyToSwitchOn,
    /// Switch on disabled (no power to the motor; where a drive starts and lands after a
    /// fault reset).
    SwitchOnDisabled,
    /// Ready to switch on.
    ReadyToSwitchOn,
    /// Switched on (power stage on, no torque).
    SwitchedOn,
    /// Operation enabled: the drive applies the commanded torque.
    OperationEnabled,
    /// Quick stop active: the drive brakes by its own quick-stop ramp.
    QuickStopActive,
    /// Fault reaction active (the drive reacts to a fault).
    FaultReactionActive,
    /// Fault.
    Fault,
}

impl State {
    /// The state a statusword shows, `None` for a bit pattern the profile does not define.
    pub fn from_statusword(sw: u16) -> Option<State> {
        // the profile's masks: bits 0-3 and 6, with bit 5 where it tells states apart
        match (sw & 0x4F, sw & 0x6F) {
            (0x00, _) => Some(State::NotReadyToSwitchOn),
            (0x40, _) => Some(State::SwitchOnDisabled),
            (0x0F, _) => Some(State::FaultReactionActive),
            (0x08, _) => Some(State::Fault),
            (_, 0x21) => Some(State::ReadyToSwitchOn),
            (_, 0x23) => Some(State::SwitchedOn),
            (_, 0x27) => Some(State::OperationEnabled),
            (_, 0x07) => Some(State::QuickStopActive),
            _ => None,
        }
    }

    /// The statusword bits this state shows (bits 0-3, 5, 6; voltage enabled from ready to
    /// switch on to quick stop).
    pub fn statusword(self) -> u16 {
        match self {
            State::NotReadyToSwitchOn => 0x00,
            State::SwitchOnDisabled => 0x40,
            State::ReadyToSwitchOn => 0x21 | SW_VOLTAGE_ENABLED,
            State::SwitchedOn => 0x23 | SW_VOLTAGE_ENABLED,
            State::OperationEnabled => 0x27 | SW_VOLTAGE_ENABLED,
            State::QuickStopActive => 0x07 | SW_VOLTAGE_ENABLED,
            State::FaultReactionActive => 0x0F,
            State::Fault => 0x08,
        }
    }

    /// The state's name as the profile writes it.
    pub fn name(self) -> &'static str {
        match self {
            State::NotReadyToSwitchOn => "not ready to switch on",
            State::SwitchOnDisabled => "switch on disabled",
            State::ReadyToSwitchOn => "ready to switch on",
            State::SwitchedOn => "switched on",
            State::OperationEnabled => "operation enabled",
            State::QuickStopActive => "quick stop active",
            State::FaultReactionActive => "fault reaction active",
            State::Fault => "fault",
        }
    }

    /// Whether the drive applies torque in this state.
    pub fn applies_torque(self) -> bool {
        matches!(self, State::OperationEnabled)
    }

    /// The drive's transition on a controlword command (the profile's transitions 2-12, 15
    /// and 16; the automatic ones, 0, 1, 13 and 14, are [`State::initialised`],
    /// [`State::on_fault`] and [`State::fault_reaction_done`]). A command that the state does not
    /// react to leaves it unchanged. `edge` says whether the fault-reset bit rose with this
    /// controlword (the reset acts on the rising edge only).
    pub fn on_command(self, cmd: DriveCommand, edge: bool) -> State {
        use DriveCommand as C;
        use State as S;
        match (self, cmd) {
            // 15: fault reset, on the rising edge of bit 7
            (S::Fault, C::FaultReset) if edge => S::SwitchOnDisabled,
            (S::Fault, _) | (S::FaultReactionActive, _) | (S::NotReadyToSwitchOn, _) => self,
            // 2
            (S::SwitchOnDisabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchOnDisabled, _) => self,
            // 3, and 3 + 4 in one step (switch on with enable operation)
            (S::ReadyToSwitchOn, C::SwitchOn) => S::SwitchedOn,
            (S::ReadyToSwitchOn, C::EnableOperation) => S::OperationEnabled,
            // 7
            (S::ReadyToSwitchOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::ReadyToSwitchOn, _) => self,
            // 4, 6, 10
            (S::SwitchedOn, C::EnableOperation) => S::OperationEnabled,
            (S::SwitchedOn, C::Shutdown) => S::ReadyToSwitchOn,
            (S::SwitchedOn, C::DisableVoltage | C::QuickStop) => S::SwitchOnDisabled,
            (S::SwitchedOn, _) => self,
            // 5, 8, 9, 11
            (S::OperationEnabled, C::SwitchOn) => S::SwitchedOn,
            (S::OperationEnabled, C::Shutdown) => S::ReadyToSwitchOn,
            (S::OperationEnabled, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::OperationEnabled, C::QuickStop) => S::QuickStopActive,
            (S::OperationEnabled, _) => self,
            // 12 (disable voltage) and 16 (enable operation, for drives whose quick-stop option
            // code allows it)
            (S::QuickStopActive, C::DisableVoltage) => S::SwitchOnDisabled,
            (S::QuickStopActive, C::EnableOperation) => S::OperationEnabled,
            (S::QuickStopActive, _) => self,
        }
    }

    /// Transition 1: the drive finished its initialisation.
    pub fn initialised(self) -> State {
        match self {
            State::NotReadyToSwitchOn => State::SwitchOnDisabled,
            s => s,
        }
    }

    /// Transition 13: a fault occurred (from any state but the fault states).
    pub fn on_fault(self) -> State {
        match self {
            State::Fault | State::FaultReactionActive => self,
            _ => State::FaultReactionActive,
        }
    }

    /// Transition 14: the fault reaction finished.
    pub fn fault_reaction_done(self) -> State {
        match self {
            State::FaultReactionActive => State::Fault,
            s => s,
        }
    }

    /// Transition 12 by the drive itself: the quick-stop ramp finished (quick-stop option
    /// codes 1-3: the drive then goes to switch on disabled).
    pub fn quick_stop_done(self) -> State {
        match self {
            State::QuickStopActive => State::SwitchOnDisabled,
            s => s,
        }
    }
}

impl std::fmt::Display for State {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A controlword decoded into the profile's device control command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveCommand {
    /// Shutdown (xxxx x110).
    Shutdown,
    /// Switch on, or disable operation (xxxx 0111).
    SwitchOn,
    /// Enable operation (xxxx 1111).
    EnableOperation,
    /// Disable voltage (xxxx xx0x).
    DisableVoltage,
    /// Quick stop (xxxx x01x).
    QuickStop,
    /// Fault reset (bit 7 set; it acts on its rising edge).
    FaultReset,
}

impl DriveCommand {
    /// Decodes a controlword (the profile's priorities: fault reset, then disable voltage, then
    /// quick stop, then the rest).
    pub fn from_controlword(cw: u16) -> DriveCommand {
        if cw & CW_FAULT_RESET != 0 {
            DriveCommand::FaultReset
        } else if cw & CW_ENABLE_VOLTAGE == 0 {
            DriveCommand::DisableVoltage
        } else if cw & CW_QUICK_STOP == 0 {
            DriveCommand::QuickStop
        } else if cw & CW_SWITCH_ON == 0 {
            DriveCommand::Shutdown
        } else if cw & CW_ENABLE_OPERATION == 0 {
            DriveCommand::SwitchOn
        } else {
            DriveCommand::EnableOperation
        }
    }
}

/// Where the master wants a drive.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Goal {
    /// Operation enabled (through fault reset, shutdown, switch on, enable operation).
    Enabled,
    /// Quick stop active from operation enabled; other states are taken to switch on disabled.
    QuickStop,
    /// Switch on disabled (no power to the motor).
    Disabled,
}

/// The controlword that moves a drive in `state` one transition toward `goal`; `last` is the
/// controlword sent before (a fault reset needs a rising edge of bit 7: after a reset that did
/// not take, the bit is cleared once before it is set again). `None` for the state means the
/// statusword was not one the profile defines: the master then disables voltage.
pub fn controlword_toward(state: Option<State>, goal: Goal, last: u16) -> u16 {
    use State as S;
    let Some(state) = state else {
        return CW_DISABLE_VOLTAGE;
    };
    match goal {
        Goal::Enabled => match state {
            S::Fault if last & CW_FAULT_RESET != 0 => CW_DISABLE_VOLTAGE,
            S::Fault => CW_FAULT_RESET,
            S::FaultReactionActive | S::NotReadyToSwitchOn | S::QuickStopActive => CW_DISABLE_VOLTAGE,
            S::SwitchOnDisabled => CW_SHUTDOWN,
            S::ReadyToSwitchOn => CW_SWITCH_ON_CMD,
            S::SwitchedOn | S::OperationEnabled => CW_ENABLE_OPERATION_CMD,
        },
        Goal::QuickStop => match state {
            S::OperationEnabled | S::QuickStopActive => CW_QUICK_STOP_CMD,
            _ => CW_DISABLE_VOLTAGE,
        },
        Goal::Disabled => CW_DISABLE_VOLTAGE,
    }
}

/// The words for a drive's error code (0x603F), by the profile's code ranges (CiA 402 /
/// CiA 301 emergency codes); a code outside them is "manufacturer-specific error".
pub fn error_code_words(code: u16) -> &'static str {
    match code {
        0x0000 => "no error",
        0x2310 => "continuous over-current",
        0x2311..=0x23FF => "over-current on the output side",
        0x2000..=0x2FFF => "current",
        0x3210 => "DC link over-voltage",
        0x3220 => "DC link under-voltage",
        0x3000..=0x3FFF => "voltage",
        0x4210 => "excess temperature of the device",
        0x4310 => "excess temperature of the drive",
        0x4000..=0x4FFF => "temperature",
        0x5000..=0x5FFF => "device hardware",
        0x6000..=0x6FFF => "device software",
        0x7121 => "motor blocked",
        0x7300..=0x73FF => "sensor (encoder) fault",
        0x7000..=0x7FFF => "additional modules",
        0x8110..=0x81FF => "communication (CAN/fieldbus) error",
        0x8611 => "following error",
        0x8612 => "reference limit",
        0x8000..=0x8FFF => "monitoring (control)",
        0x9000..=0x9FFF => "external error",
        0xFF00..=0xFFFF => "manufacturer-specific error",
        _ => "unknown error class",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [State; 8] = [
        State::NotReadyToSwitchOn,
        State::SwitchOnDisabled,
        State::ReadyToSwitchOn,
        State::SwitchedOn,
        State::OperationEnabled,
        State::QuickStopActive,
        State::FaultReactionActive,
        State::Fault,
    ];

    #[test]
    fn statusword_round_trips_for_every_state_with_noise_in_other_bits() {
        for s in ALL {
            let sw = s.statusword();
            assert_eq!(State::from_statusword(sw), Some(s), "{s} {sw:#06x}");
            // bits 4 (voltage), 7 (warning), 8-15 (manufacturer, target reached, …) do not
            // change the state
            for extra in [SW_WARNING, 0x0100, 0x0400, 0x8000, 0xFF80] {
                assert_eq!(State::from_statusword(sw | extra), Some(s), "{s} | {extra:#x}");
            }
        }
        // patterns the profile does not define
        assert_eq!(State::from_statusword(0x0001), None);
        assert_eq!(State::from_statusword(0x0003), None);
        assert_eq!(State::from_statusword(0x0025), None);
        // bit 6 set with bits 0-3 not all zero is not "switch on disabled"
        assert_eq!(State::from_statusword(0x0041), None);
    }

    #[test]
    fn controlword_decoding_follows_the_profile_table() {
        assert_eq!(DriveCommand::from_controlword(0x06), DriveCommand::Shutdown);
        assert_eq!(DriveCommand::from_controlword(0x0E), DriveCommand::Shutdown);
        assert_eq!(DriveCommand::from_controlword(0x07), DriveCommand::SwitchOn);
        assert_eq!(DriveCommand::from_controlword(0x0F), DriveCommand::EnableOperation);
        assert_eq!(DriveCommand::from_controlword(0x00), DriveCommand::DisableVoltage);
        assert_eq!(DriveCommand::from_controlword(0x0D), DriveCommand::DisableVoltage);
        assert_eq!(DriveCommand::from_controlword(0x02), DriveCommand::QuickStop);
        assert_eq!(DriveCommand::from_controlword(0x0B), DriveCommand::QuickStop);
        assert_eq!(DriveCommand::from_controlword(0x80), DriveCommand::FaultReset);
        assert_eq!(DriveCommand::from_controlword(0x8F), DriveCommand::FaultReset);
        // the constants decode to themselves
        assert_eq!(DriveCommand::from_controlword(CW_SHUTDOWN), DriveCommand::Shutdown);
        assert_eq!(DriveCommand::from_controlword(CW_SWITCH_ON_CMD), DriveCommand::SwitchOn);
        assert_eq!(
            DriveCommand::from_controlword(CW_ENABLE_OPERATION_CMD),
            DriveCommand::EnableOperation
        );
        assert_eq!(
            DriveCommand::from_controlword(CW_DISABLE_VOLTAGE),
            DriveCommand::DisableVoltage
        );
        assert_eq!(
            DriveCommand::from_controlword(CW_QUICK_STOP_CMD),
            DriveCommand::QuickStop
        );
    }

    /// Every transition of the profile, numbered as it numbers them.
    #[test]
    fn every_transition() {
        use DriveCommand as C;
        use State as S;
        let table: [(u8, S, C, S); 16] = [
            (2, S::SwitchOnDisabled, C::Shutdown, S::ReadyToSwitchOn),
            (3, S::ReadyToSwitchOn, C::SwitchOn, S::SwitchedOn),
            (4, S::SwitchedOn, C::EnableOperation, S::OperationEnabled),
            (5, S::OperationEnabled, C::SwitchOn, S::SwitchedOn),
            (6, S::SwitchedOn, C::Shutdown, S::ReadyToSwitchOn),
            (7, S::ReadyToSwitchOn, C::DisableVoltage, S::SwitchOnDisabled),
            (7, S::ReadyToSwitchOn, C::QuickStop, S::SwitchOnDisabled),
            (8, S::OperationEnabled, C::Shutdown, S::ReadyToSwitchOn),
            (9, S::OperationEnabled, C::DisableVoltage, S::SwitchOnDisabled),
            (10, S::SwitchedOn, C::DisableVoltage, S::SwitchOnDisabled),
            (10, S::SwitchedOn, C::QuickStop, S::SwitchOnDisabled),
            (11, S::OperationEnabled, C::QuickStop, S::QuickStopActive),
            (12, S::QuickStopActive, C::DisableVoltage, S::SwitchOnDisabled),
            (15, S::Fault, C::FaultReset, S::SwitchOnDisabled),
            (16, S::QuickStopActive, C::EnableOperation, S::OperationEnabled),
            (34, S::ReadyToSwitchOn, C::EnableOperation, S::OperationEnabled),
        ];
        for (n, from, cmd, to) in table {
            assert_eq!(from.on_command(cmd, true), to, "transition {n}: {from} + {cmd:?}");
        }
        // the automatic ones
        assert_eq!(S::NotReadyToSwitchOn.initialised(), S::SwitchOnDisabled); // 1
        for s in ALL {
            let f = s.on_fault(); // 13
            if matches!(s, S::Fault | S::FaultReactionActive) {
                assert_eq!(f, s);
            } else {
                assert_eq!(f, S::FaultReactionActive, "13 from {s}");
            }
        }
        assert_eq!(S::FaultReactionActive.fault_reaction_done(), S::Fault); // 14
        assert_eq!(S::QuickStopActive.quick_stop_done(), S::SwitchOnDisabled); // 12 by the drive
        assert_eq!(S::OperationEnabled.quick_stop_done(), S::OperationEnabled);
        assert_eq!(S::Fault.initialised(), S::Fault);
    }

    #[test]
    fn commands_a_state_ignores_leave_it_unchanged() {
        use DriveCommand as C;
        let cmds = [
            C::Shutdown,
            C::SwitchOn,
            C::EnableOperation,
            C::DisableVoltage,
            C::QuickStop,
            C::FaultReset,
        ];
        for s in ALL {
            for c in cmds {
                let to = s.on_command(c, true);
                // the only ways out of a fault state are the reset (from Fault) and the
                // automatic transition 14
                if matches!(s, State::FaultReactionActive | State::NotReadyToSwitchOn) {
                    assert_eq!(to, s, "{s} + {c:?}");
                }
                if s == State::Fault && c != C::FaultReset {
                    assert_eq!(to, s);
                }
                // nothing but enable operation reaches operation enabled
                if to == State::OperationEnabled && s != State::OperationEnabled {
                    assert_eq!(c, C::EnableOperation, "{s} + {c:?}");
                }
                // switch on disabled only leaves by shutdown
                if s == State::SwitchOnDisabled && c != C::Shutdown {
                    assert_eq!(to, s, "{s} + {c:?}");
                }
            }
        }
        // a fault reset without a rising edge does nothing
        assert_eq!(State::Fault.on_command(C::FaultReset, false), State::Fault);
    }

    /// The master's controlwords, fed to a drive that follows the profile, reach each goal
    /// from every state, including a fault that needs two resets.
    #[test]
    fn master_reaches_every_goal_from_every_state() {
        for start in ALL {
            for goal in [Goal::Enabled, Goal::QuickStop, Goal::Disabled] {
                let mut s = start;
                let mut last = 0u16;
                // the drive's automatic transitions happen between cycles
                for _ in 0..10 {
                    let cw = controlword_toward(Some(s), goal, last);
                    let edge = cw & CW_FAULT_RESET != 0 && last & CW_FAULT_RESET == 0;
                    s = s.on_command(DriveCommand::from_controlword(cw), edge);
                    s = s.fault_reaction_done().initialised();
                    last = cw;
                }
                let want = match (goal, start) {
                    (Goal::Enabled, _) => State::OperationEnabled,
                    (Goal::QuickStop, State::OperationEnabled | State::QuickStopActive) => State::QuickStopActive,
                    (Goal::QuickStop, _) | (Goal::Disabled, _) => match start {
                        State::Fault | State::FaultReactionActive => State::Fault,
                        _ => State::SwitchOnDisabled,
                    },
                };
                assert_eq!(s, want, "from {start} toward {goal:?}");
            }
        }
        // enabling from a fault: reset (rising edge), and after a reset that did not take, a
        // cleared bit before the next
        assert_eq!(controlword_toward(Some(State::Fault), Goal::Enabled, 0), CW_FAULT_RESET);
        assert_eq!(controlword_toward(Some(State::Fault), Goal::Enabled, CW_FAULT_RESET), 0);
        // a quick stop from operation enabled is the quick stop command, held
        assert_eq!(
            controlword_toward(Some(State::OperationEnabled), Goal::QuickStop, 0x0F),
            0x02
        );
        assert_eq!(
            controlword_toward(Some(State::QuickStopActive), Goal::QuickStop, 0x02),
            0x02
        );
        // an undefined statusword: disable voltage
        assert_eq!(controlword_toward(None, Goal::Enabled, 0), CW_DISABLE_VOLTAGE);
    }

    #[test]
    fn error_codes_in_words() {
        assert_eq!(error_code_words(0x7300), "sensor (encoder) fault");
        assert_eq!(error_code_words(0x8611), "following error");
        assert_eq!(error_code_words(0x3210), "DC link over-voltage");
        assert_eq!(error_code_words(0xFF12), "manufacturer-specific error");
        assert_eq!(error_code_words(0x0000), "no error");
        assert_eq!(error_code_words(0x1234), "unknown error class");
    }
}
