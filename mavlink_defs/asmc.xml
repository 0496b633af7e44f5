<?xml version="1.0"?>
<mavlink>
  <!-- ASMC quadcopter project dialect (MAVLink 2 only: message ids above 255).
       Message id range used here: 46000 - 46099.
       Why this range: pymavlink's dialect XMLs (all.xml and every file it lists) use
       common 0-12920 (+ test 17000-17158), uAvionix 10001-10008, loweheiser 10151,
       ardupilotmega 11000-11060, icarous 42000-42999, cubepilot 50000-50099,
       csAirLink 52000-52099, storm32/AVSSUAS 60000-60099; all.xml says new official
       allocations continue from 52100 upward. 46000-46099 lies in a gap that no dialect
       uses and that the allocation scheme does not hand out next.
       tests/test_mavlink_defs.py checks that no pymavlink dialect uses these ids or names.
       Field order: MAVLink 2 reorders fields by size on the wire; the order below is the
       order of the generated Python constructor arguments. -->
  <include>ardupilotmega.xml</include>
  <enums>
    <enum name="ASMC_CONTROLLER_ID">
      <description>Which control law is flying (firmware parameter CTL_TYPE).</description>
      <entry value="0" name="ASMC_CONTROLLER_ASMC">
        <description>Adaptive sliding mode controller with mass/hover-thrust adaptation (project default).</description>
      </entry>
      <entry value="1" name="ASMC_CONTROLLER_SMC">
        <description>Classical sliding mode controller (thesis section 4.5), fixed design mass.</description>
      </entry>
      <entry value="2" name="ASMC_CONTROLLER_ASMC_THESIS">
        <description>Adaptive sliding mode controller exactly as in the thesis (additive disturbance adaptation only).</description>
      </entry>
      <entry value="3" name="ASMC_CONTROLLER_ASMC_FIXED">
        <description>The project ASMC in int32 fixed-point arithmetic (docs/fixed-point.md).</description>
      </entry>
    </enum>
    <enum name="ASMC_SAT_FLAGS" bitmask="true">
      <description>Saturation flags reported by the mixer and controller. Adaptation and integrators freeze while a relevant flag is set.</description>
      <entry value="1" name="ASMC_SAT_THRUST_UPPER">
        <description>Collective thrust U1 clipped at its upper limit.</description>
      </entry>
      <entry value="2" name="ASMC_SAT_THRUST_LOWER">
        <description>Collective thrust U1 clipped at its lower limit.</description>
      </entry>
      <entry value="4" name="ASMC_SAT_ROLL_PITCH">
        <description>Roll or pitch torque (U2, U3) could not be produced in full.</description>
      </entry>
      <entry value="8" name="ASMC_SAT_YAW">
        <description>Yaw torque U4 could not be produced in full.</description>
      </entry>
      <entry value="16" name="ASMC_SAT_MOTOR_MAX">
        <description>At least one rotor speed command clipped at MOT_OMEGA_MAX.</description>
      </entry>
      <entry value="32" name="ASMC_SAT_MOTOR_MIN">
        <description>At least one rotor speed command clipped at MOT_OMEGA_MIN.</description>
      </entry>
      <entry value="64" name="ASMC_SAT_TILT">
        <description>Commanded tilt limited by the attitude reference limit.</description>
      </entry>
      <entry value="128" name="ASMC_SAT_ADAPT_FROZEN">
        <description>Adaptive estimates frozen (saturation or estimate at its bound).</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="46000" name="ASMC_STATUS">
      <description>Controller internals of the sliding mode controllers, streamed at 20-50 Hz.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (time since firmware boot).</field>
      <field type="float" name="sigma_x" units="m/s">Sliding surface value, north position channel.</field>
      <field type="float" name="sigma_y" units="m/s">Sliding surface value, east position channel.</field>
      <field type="float" name="sigma_z" units="m/s">Sliding surface value, down (altitude) channel.</field>
      <field type="float" name="sigma_roll" units="rad/s">Sliding surface value, roll channel.</field>
      <field type="float" name="sigma_pitch" units="rad/s">Sliding surface value, pitch channel.</field>
      <field type="float" name="sigma_yaw" units="rad/s">Sliding surface value, yaw channel.</field>
      <field type="float[3]" name="dist_hat_lin" units="m/s/s">Adaptive additive disturbance estimates beta_hat, x y z (NED acceleration).</field>
      <field type="float[3]" name="dist_hat_ang" units="rad/s/s">Adaptive additive disturbance estimates beta_hat, roll pitch yaw (angular acceleration).</field>
      <field type="float" name="mass_hat_kg" units="kg">Mass estimate used by the controller (design mass when not adapted).</field>
      <field type="float" name="hover_thrust_n" units="N">Hover thrust estimate (collective thrust U1 at hover).</field>
      <field type="float[3]" name="inertia_hat" units="kg.m^2">Inertia estimates Ixx Iyy Izz (design values when not adapted).</field>
      <field type="float[3]" name="pos_ref_ned" units="m">Position reference, local NED.</field>
      <field type="float[3]" name="vel_ref_ned" units="m/s">Velocity reference, local NED.</field>
      <field type="float[3]" name="att_ref" units="rad">Attitude reference roll pitch yaw.</field>
      <field type="uint16_t" name="sat_flags" enum="ASMC_SAT_FLAGS" display="bitmask">Saturation flags.</field>
      <field type="uint8_t" name="controller_id" enum="ASMC_CONTROLLER_ID">Control law in use.</field>
    </message>
    <message id="46001" name="ROTOR_STATUS">
      <description>Rotor speeds and control signals, streamed at the telemetry rate.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (time since firmware boot).</field>
      <field type="float[4]" name="omega_cmd" units="rad/s">Commanded rotor speeds, rotors 1-4.</field>
      <field type="float[4]" name="omega_meas" units="rad/s">Measured (or simulated) rotor speeds, rotors 1-4; NaN when not measured.</field>
      <field type="float" name="thrust_n" units="N">Control signal U1: collective thrust.</field>
      <field type="float[3]" name="torque_nm" units="N.m">Control signals U2 U3 U4: roll, pitch, yaw torques.</field>
    </message>
    <message id="46002" name="TASK_STATS">
      <description>Scheduler statistics of one task; the firmware sends one message per task, cycling through the task table.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (time since firmware boot).</field>
      <field type="uint8_t" name="task_index">Index of the task in the scheduler table (0-based).</field>
      <field type="uint8_t" name="task_count">Number of tasks in the scheduler table.</field>
      <field type="char[16]" name="name">Task name, NUL-terminated if shorter than 16 characters.</field>
      <field type="float" name="rate_hz" units="Hz">Scheduled rate.</field>
      <field type="float" name="budget_us" units="us">Time budget per run.</field>
      <field type="float" name="mean_us" units="us">Mean run time.</field>
      <field type="float" name="max_us" units="us">Maximum run time.</field>
      <field type="float" name="p99_us" units="us">99th percentile run time.</field>
      <field type="uint32_t" name="run_count">Number of runs since boot.</field>
      <field type="uint32_t" name="overrun_count">Number of runs that exceeded budget_us.</field>
    </message>
    <message id="46003" name="ESTIMATOR_INNOVATIONS">
      <description>The fusion estimator's last innovation (measurement minus the prediction at the measurement's time) and its variance S per source and NED axis, as PX4's estimator_innovations / estimator_innovation_variances log topics hold them; the test ratio of a sample is innov^2 / (innov_var * gate_sigma^2), rejected above 1 (ESTIMATOR_STATUS carries the per-source maxima). Streamed at 10 Hz (the GPS rate) with the modelled sensors only. NaN where a source was never fused; the *_count fields tell a new measurement from a repeated sample.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (time since firmware boot).</field>
      <field type="float[3]" name="gps_pos_innov" units="m">GPS position innovation, north east down.</field>
      <field type="float[3]" name="gps_pos_innov_var" units="m^2">GPS position innovation variance, north east down.</field>
      <field type="float[3]" name="gps_vel_innov" units="m/s">GPS velocity innovation, north east down.</field>
      <field type="float[3]" name="gps_vel_innov_var" units="m^2/s^2">GPS velocity innovation variance, north east down.</field>
      <field type="float[3]" name="ev_pos_innov" units="m">Vision (motion capture) position innovation, north east down.</field>
      <field type="float[3]" name="ev_pos_innov_var" units="m^2">Vision position innovation variance, north east down.</field>
      <field type="float" name="baro_innov" units="m">Barometer height innovation (down).</field>
      <field type="float" name="baro_innov_var" units="m^2">Barometer height innovation variance.</field>
      <field type="float" name="gate_sigma">Innovation gate in standard deviations.</field>
      <field type="uint32_t" name="gps_count">GPS fixes processed since boot (fused or rejected).</field>
      <field type="uint32_t" name="ev_count">Vision samples processed since boot.</field>
      <field type="uint32_t" name="baro_count">Barometer samples processed since boot.</field>
    </message>
  </messages>
</mavlink>
