# The press's CAN segment, CANopen style (CiA 301): one analog I/O node (node-id 0x10) at 1 Mbit/s that reads
# the displacement transducer and both chamber pressure transducers and drives the servo valve and the holding
# valve. rx/tx are from the controller's point of view. Units: SI (m, Pa, V, s); scaling to wire units is here.
# Check it: `pressctl config check config/frames/canopen-aio.yaml` (prints the bus load; > 70 % is refused).
# Export for candump / SavvyCAN users: `pressctl dbc --out canopen-aio.dbc`.
#
# The 1 ms cycle: the controller sends RPDO1 (command) then SYNC; on SYNC the node applies the command,
# samples its inputs and sends TPDO1 (x1, p1, p2 packed into one 8-byte frame to keep the load down) and every
# 10th SYNC TPDO2 (its own alive counter, status and the permissive input of the e-stop chain; also sent at once
# when the permissive input changes). Worst-case load about 30 % of 1 Mbit/s.

description: CANopen analog I/O node 0x10 at 1 Mbit/s (x1/p1/p2 in one TPDO, valve + holding valve RPDO)
bitrate_bps: 1000000
node_id: 0x10

frames:
  - name: nmt
    id: 0x000
    direction: tx
    kind: nmt
    dlc: 2
    doc: NMT node control (0x01 start, 0x02 stop, 0x80 pre-operational, 0x81 reset node, 0x82 reset communication)
    signals:
      - {name: nmt_command, start_byte: 0, type: uint8, doc: NMT command specifier}
      - {name: nmt_node, start_byte: 1, type: uint8, doc: addressed node-id (0 = all nodes)}

  - name: sync
    id: 0x080
    direction: tx
    kind: sync
    dlc: 0
    period_s: 0.001
    doc: SYNC; the controller produces it after the command in timer pacing (it is the control cycle)

  - name: tpdo1_sensors
    id: 0x190            # 0x180 + node-id
    direction: rx
    dlc: 8
    period_s: 0.001
    timeout_s: 0.005     # 5 missed cycles; the loop's feedback_timeout_cycles acts sooner
    doc: displacement and chamber pressures, sampled on SYNC (CiA 406 position, CiA 404 process values)
    signals:
      - {name: x1_m, start_byte: 0, type: int32, scale: 1.0e-7, unit: m, min: -0.05, max: 1.0,
         doc: "ram displacement, 0.1 um per LSB, +x downwards"}
      - {name: p1_pa, start_byte: 4, type: uint16, scale: 400.0, unit: Pa, min: 0.0, max: 2.6e+7,
         doc: "cap-side pressure, 400 Pa per LSB (0..26.2 MPa)"}
      - {name: p2_pa, start_byte: 6, type: uint16, scale: 400.0, unit: Pa, min: 0.0, max: 2.6e+7,
         doc: "rod-side pressure, 400 Pa per LSB"}

  - name: tpdo2_status
    id: 0x290            # 0x280 + node-id
    direction: rx
    dlc: 3
    period_s: 0.01       # every 10th SYNC, and at once when the permissive input changes (event-driven)
    timeout_s: 0.05
    doc: the node's alive counter, status bits (1 outputs safe, 2 command timeout latched, 4 sensor fault, 8 permissive open) and its permissive input
    signals:
      - {name: dev_alive, start_byte: 0, type: uint8, doc: incremented by the node with every TPDO2}
      - {name: dev_status, start_byte: 1, type: uint8, doc: "bit 0 outputs forced safe, bit 1 command timeout, bit 2 sensor fault, bit 3 permissive open"}
      - {name: permissive, start_byte: 2, bit: 0, type: bool, doc: "the permissive input (e-stop / safety chain): 1 closed, the axis may be enabled; 0 open, the node's outputs are safe by wire"}

  - name: rpdo1_command
    id: 0x210            # 0x200 + node-id
    direction: tx
    dlc: 4
    period_s: 0.001
    timeout_s: 0.005     # the node's command timeout: valve null + holding valve closed by itself
    doc: servo valve setpoint (CiA 408 0x6300 style, 0x4000 = 100 % = 10 V), holding valve, alive counter
    signals:
      - {name: u_v, start_byte: 0, type: int16, scale: 6.103515625e-4, unit: V, min: -10.0, max: 10.0,
         doc: "valve command, 10 V / 16384 per LSB"}
      - {name: holding_valve_open, start_byte: 2, bit: 0, type: bool, doc: holding (load-holding) valve open}
      - {name: alive, start_byte: 3, type: uint8, doc: incremented by the controller with every command}

  - name: emcy
    id: 0x090            # 0x080 + node-id
    direction: rx
    kind: emcy
    dlc: 8
    doc: emergency (CiA 301); code 0 = error reset
    signals:
      - {name: emcy_code, start_byte: 0, type: uint16, doc: "error code (0x7301..3 sensor, 0x8100 stopped, 0x8250 command timeout)"}
      - {name: emcy_register, start_byte: 2, type: uint8, doc: error register 0x1001}
      - {name: emcy_info, start_byte: 3, type: uint32, doc: manufacturer-specific}

  - name: heartbeat
    id: 0x710            # 0x700 + node-id
    direction: rx
    kind: heartbeat
    dlc: 1
    period_s: 0.1
    timeout_s: 0.35
    doc: heartbeat (producer time 100 ms); NMT state 0 boot-up, 4 stopped, 5 operational, 127 pre-operational
    signals:
      - {name: nmt_state, start_byte: 0, type: uint8}
