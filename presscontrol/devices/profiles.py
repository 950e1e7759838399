"""Device-profile constants shared by the set-up code, the simulated devices and the tests: one place.

CiA 408 (fluid power: proportional valves). The controlword 0x6040 / statusword 0x6041 bits as presscontrol
uses them (the simulated valve implements exactly this; check a real valve's manual, see
docs/commissioning-canopen.md):

* controlword bit 0 ``D`` (leave Disabled), bit 1 ``H`` (Hold), bit 2 ``M`` (Device mode active), bit 3 ``R``
  (fault reset, on its rising edge). ``D H M`` = 000 requests Disabled, 011 Hold, 111 Device mode active;
  other combinations are ignored.
* statusword bits 0-2 acknowledge the state (000 Disabled, 011 Hold, 111 Device mode active), bit 3 is set
  in Fault (fault reaction applied), bit 4 ``ready`` (no fault pending).
* Disabled: spool at null, setpoints ignored. Hold: spool at the hold setpoint 0x6314:1. Device mode active:
  spool follows 0x6300:1. Fault: the fault reaction 0x2010 (0: spool null, 1: hold setpoint 0x6314:1).
* spool values: INT16, 0x4000 = 100 % (10 V equivalent at the valve's electrical interface).
"""

from __future__ import annotations

# CiA 408 valve
CW_D, CW_H, CW_M, CW_R = 0x01, 0x02, 0x04, 0x08
CW_DISABLE, CW_HOLD, CW_ACTIVE = 0x0000, CW_D | CW_H, CW_D | CW_H | CW_M
SW_FAULT, SW_READY = 0x08, 0x10
VALVE_DISABLED, VALVE_HOLD, VALVE_ACTIVE, VALVE_FAULT = "DISABLED", "HOLD", "DEVICE_MODE_ACTIVE", "FAULT"
VALVE_STATE_BITS = {VALVE_DISABLED: 0b000, VALVE_HOLD: 0b011, VALVE_ACTIVE: 0b111, VALVE_FAULT: 0b000}
FAULT_REACTION_NULL, FAULT_REACTION_HOLD = 0, 1
SPOOL_FULL_SCALE = 0x4000          # raw value of 100 % spool opening
VALVE_FAULT_REACTION = 0x2010      # manufacturer object: comms-timeout fault reaction
VALVE_RPDO_TIMEOUT = 0x2011        # manufacturer object: setpoint RPDO timeout, ms (0: off)
OBJ_CONTROLWORD, OBJ_STATUSWORD, OBJ_DEVICE_MODE, OBJ_CONTROL_MODE = 0x6040, 0x6041, 0x6042, 0x6043
OBJ_SETPOINT, OBJ_ACTUAL, OBJ_HOLD_SETPOINT = 0x6300, 0x6301, 0x6314

# EMCY codes (CiA 301 table 21; the valve's own from CiA 408's device-specific range)
EMCY_HEARTBEAT = 0x8130            # life guard / heartbeat error: the controller's heartbeat was lost
EMCY_RPDO_TIMEOUT = 0x8250         # RPDO timeout
EMCY_VALVE_CONTROL = 0xFF01        # device specific: valve control fault (used for an injected fault)

# CiA 401 I/O node
OBJ_DIGITAL_IN, OBJ_DIGITAL_OUT, OBJ_ERROR_MODE_OUT, OBJ_ERROR_VALUE_OUT = 0x6000, 0x6200, 0x6206, 0x6207
# CiA 404 measuring node
OBJ_AI_PV16, OBJ_AI_PV32, OBJ_AI_STATUS = 0x7130, 0x9130, 0x6150

# NMT states as the heartbeat carries them
NMT_STATE_NAMES = {0: "BOOT-UP", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OPERATIONAL"}


def valve_statusword(state: str, fault_pending: bool) -> int:
    sw = VALVE_STATE_BITS[state]
    if state == VALVE_FAULT:
        sw |= SW_FAULT
    if not fault_pending:
        sw |= SW_READY
    return sw


def valve_state_from_statusword(sw: int) -> str:
    if sw & SW_FAULT:
        return VALVE_FAULT
    for name, bits in VALVE_STATE_BITS.items():
        if name != VALVE_FAULT and sw & 0x07 == bits:
            return name
    return f"UNKNOWN(0x{sw:04X})"
