# A press with three CANopen nodes at 1 Mbit/s: a CiA 408 servo valve, a CiA 404 transducer node
# (displacement and both chamber pressures) and a CiA 401 I/O node (e-stop chain and enable permissive in,
# holding valve out). The EDS files are the simulated devices' (config/eds/); for a real press put the
# vendors' EDS/DCF files and identities here (docs/commissioning-canopen.md).
# Check it against the bus: `pressctl can scan --config config/canopen/press-3nodes.yaml`.
interface: null          # null: python-can's configuration (~/can.conf, CAN_INTERFACE); or socketcan, pcan, ...
channel: null            # null: python-can's configuration (CAN_CHANNEL); or can0, vcan0, PCAN_USBBUS1, ...
bitrate_bps: 1000000
sync_period_s: 0.001
master_node_id: 0x7F
master_heartbeat_s: 0.05
sdo_timeout_s: 0.3
boot_timeout_s: 2.0

nodes:
  - name: valve
    node_id: 0x20
    profile: valve_cia408
    eds: ../eds/sim-valve-cia408.eds
    vendor_id: 0x00505343
    product_code: 0x0408
    revision: 0x00010000
    heartbeat_producer_s: 0.1
    heartbeat_consumer_s: 0.35
    master_heartbeat_timeout_s: 0.2     # the valve faults (fault reaction 0x2010) when the controller goes quiet
    rpdos:
      - number: 1
        transmission_type: 1            # applied on the next SYNC
        timeout_s: 0.005
        doc: controlword, spool setpoint, controller alive counter
        entries:
          - {index: 0x6040, signal: valve_controlword, doc: CiA 408 controlword}
          - {index: 0x6300, subindex: 1, signal: u_v, scale: 6.103515625e-4, unit: V, min: -10.0, max: 10.0,
             doc: "spool setpoint, 0x4000 = 100 % = 10 V"}
          - {index: 0x2012, signal: alive, doc: incremented by the controller with every command}
    tpdos:
      - number: 1
        transmission_type: 1
        timeout_s: 0.005
        doc: statusword and spool actual value
        entries:
          - {index: 0x6041, signal: valve_statusword}
          - {index: 0x6301, subindex: 1, signal: valve_spool_v, scale: 6.103515625e-4, unit: V}
    sdo_writes:
      - {index: 0x6042, value: 1, doc: "device mode 1: setpoint via the bus"}
      - {index: 0x6043, value: 1, doc: "control mode 1: spool position control"}
      - {index: 0x6314, subindex: 1, value: 0, doc: "hold setpoint: spool null"}
      - {index: 0x2010, value: 1, doc: "fault reaction: hold setpoint"}
      - {index: 0x2011, value: 5, doc: "setpoint RPDO timeout 5 ms"}

  - name: transducers
    node_id: 0x30
    profile: transducer_cia404
    eds: ../eds/sim-transducer-cia404.eds
    vendor_id: 0x00505343
    product_code: 0x0404
    revision: 0x00010000
    heartbeat_producer_s: 0.1
    heartbeat_consumer_s: 0.35
    tpdos:
      - number: 1
        transmission_type: 1
        timeout_s: 0.005
        doc: displacement and chamber pressures, sampled on SYNC
        entries:
          - {index: 0x9130, subindex: 1, signal: x1_m, scale: 1.0e-7, unit: m, min: -0.05, max: 1.0,
             doc: "ram displacement, 0.1 um per LSB, +x downwards"}
          - {index: 0x7130, subindex: 2, signal: p1_pa, scale: 800.0, unit: Pa, min: 0.0, max: 2.6e+7,
             doc: "cap-side pressure, 800 Pa per LSB"}
          - {index: 0x7130, subindex: 3, signal: p2_pa, scale: 800.0, unit: Pa, min: 0.0, max: 2.6e+7,
             doc: "rod-side pressure, 800 Pa per LSB"}
      - number: 2
        transmission_type: 10           # every 10th SYNC
        timeout_s: 0.05
        doc: channel status (CiA 404 0x6150)
        entries:
          - {index: 0x6150, subindex: 1, signal: x1_status}
          - {index: 0x6150, subindex: 2, signal: p1_status}
          - {index: 0x6150, subindex: 3, signal: p2_status}

  - name: io
    node_id: 0x40
    profile: io_cia401
    eds: ../eds/sim-io-cia401.eds
    vendor_id: 0x00505343
    product_code: 0x0401
    revision: 0x00010000
    heartbeat_producer_s: 0.1
    heartbeat_consumer_s: 0.35
    master_heartbeat_timeout_s: 0.2     # outputs to their error values when the controller goes quiet
    tpdos:
      - number: 1
        transmission_type: 1
        timeout_s: 0.005
        entries:
          - index: 0x6000
            subindex: 1
            bits: [{bit: 0, signal: estop_ok}, {bit: 1, signal: enable_permissive}]
    rpdos:
      - number: 1
        transmission_type: 1
        timeout_s: 0.005
        entries:
          - index: 0x6200
            subindex: 1
            bits: [{bit: 0, signal: holding_valve_open}]
    sdo_writes:
      - {index: 0x6206, subindex: 1, value: 0x01, doc: "output 1 (holding valve) takes its error value on a communication fault"}
      - {index: 0x6207, subindex: 1, value: 0x00, doc: "error value: holding valve closed"}
