<?xml version="1.0"?>
<!--
  QAV250 quadrotor: the paper's vehicle, as a self-contained JSBSim model.

  The vehicle: Lumenier QAV250 carbon frame (250 mm motor-to-motor diagonal), 843 g all-up mass,
  four T-Motor V2207 1950 kV motors with 5-inch props on a 4S LiPo, Pixhawk 4 mini autopilot.

  How it flies in JSBSim: no <propulsion> engines. Each motor is a first-order lag on its command
  (fcs/motor-cmd-norm-N, 0..1, written by etasmc_sitl.plant every physics step), a static thrust
  table and a static torque table; the thrust forces, the yaw reaction moment and the rotor
  (induced) drag are <external_reactions>. Axes: <location> is JSBSim's structural frame (x aft,
  y right, z up, metres); force <direction> is the body frame (x forward, y right, z down).

  Motor numbering and spin follow PX4's quad-X: 0 front-right, 1 aft-left, 2 front-left,
  3 aft-right; motors 0 and 1 turn counter-clockwise seen from above, so raising them yaws the
  airframe nose-right (positive yaw moment about body z, down); 2 and 3 the other way.
  The same order and signs hold for JSBSim's F450, checked on jsbsim 1.3.3.
-->
<fdm_config name="QAV250" version="2.0" release="BETA">

  <fileheader>
    <author>etasmc_sitl</author>
    <description>843 g QAV250 quadrotor with 5-inch props, thrust/torque tables, motor lag and rotor drag</description>
    <reference refID="qav250" author="Lumenier" title="QAV250 mini FPV quadcopter frame, 250 mm diagonal" date="2015"/>
    <reference refID="tmotor" author="T-Motor" title="V2207 V2.0 1950KV bench table, 4S, 5-inch props" date="2019"/>
    <reference refID="faessler" author="M. Faessler, A. Franchi, D. Scaramuzza"
               title="Differential flatness of quadrotor dynamics subject to rotor drag (RA-L 3(2))" date="2018"/>
  </fileheader>

  <metrics>
    <!-- Reference area and lengths for the body (bluff-body) drag in <aerodynamics>. Side view of
         the airframe: battery 75 x 35 mm (26 cm2), stack and stand-offs 50 x 30 mm (15 cm2), four
         motor bells seen edge-on about 28 x 15 mm with two of them hidden (9 cm2), frame plates,
         camera, antenna and wires (about 25 cm2): about 75 cm2 = 0.0075 m2. -->
    <wingarea unit="M2"> 0.0075 </wingarea>
    <!-- span = chord = motor-to-motor side of the square, 250 mm / sqrt(2) = 0.177 m; only the
         (zero) aerodynamic moments use these. -->
    <wingspan unit="M"> 0.177 </wingspan>
    <chord unit="M"> 0.177 </chord>
    <location name="AERORP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <!-- All-up mass from the paper: 843 g (frame, motors, props, 4-in-1 ESC, Pixhawk 4 mini, GPS,
         receiver, 4S battery). -->
    <emptywt unit="KG"> 0.843 </emptywt>
    <!-- Inertia from the parts, about the CG (taken at the geometric centre):
         * motor + prop at each arm tip: 33 g + 5 g = 38 g at x = y = 0.125 / sqrt(2) = 0.0884 m:
           Ixx = Iyy = 4 x 0.038 x 0.0884^2 = 1.19e-3; Izz = 2 x that = 2.38e-3 kg m2
         * four carbon arms, 12 g each, rods of 0.125 m from the centre along the diagonals:
           per arm m L^2 / 3 = 6.25e-5 about z, half that about x and y:
           Ixx = Iyy = 1.25e-4, Izz = 2.5e-4 kg m2
         * the rest, 843 - 152 - 48 = 643 g (battery 185 g, plates, stack, Pixhawk 4 mini, GPS,
           receiver, camera, wiring), as a box 0.12 m long (x), 0.06 m wide (y), 0.08 m tall (z):
           Ixx = m (0.06^2 + 0.08^2) / 12 = 5.4e-4, Iyy = m (0.12^2 + 0.08^2) / 12 = 1.11e-3,
           Izz = m (0.12^2 + 0.06^2) / 12 = 9.6e-4 kg m2
         Sums: Ixx = 1.85e-3, Iyy = 2.43e-3, Izz = 3.59e-3 kg m2 (published 250-class figures are
         2e-3 to 4e-3). -->
    <ixx unit="KG*M2"> 0.00185 </ixx>
    <iyy unit="KG*M2"> 0.00243 </iyy>
    <izz unit="KG*M2"> 0.00359 </izz>
    <ixy unit="KG*M2"> 0 </ixy>
    <ixz unit="KG*M2"> 0 </ixz>
    <iyz unit="KG*M2"> 0 </iyz>
    <location name="CG" unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <!-- The corners of the frame's centre bottom plate (about 120 mm long by 60 mm wide, hence
         x = +-0.06, y = +-0.03), 40 mm below the CG (battery strapped on top, stack in the
         middle, so the CG sits well above the bottom plate). Friction 0.8 static / 0.5 dynamic
         as JSBSim's F450 (carbon on a floor); rolling friction 0.5 because these are skids, not
         wheels. Spring: 4 x 3000 N/m sinks the 8.27 N vehicle by 0.7 mm; damping 60 N s/m per
         contact is about critical for a quarter of the mass (2 sqrt(3000 x 0.21) = 50). Four
         contacts: the F450's Gear.xml warns that JSBSim's ground trim struggles with four, but
         this model is never trimmed (it starts resting on its springs and is flown up). -->
    <contact name="bottom_front_right" type="BOGEY">
      <location unit="M"> <x> -0.06 </x> <y> 0.03 </y> <z> -0.04 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact name="bottom_front_left" type="BOGEY">
      <location unit="M"> <x> -0.06 </x> <y> -0.03 </y> <z> -0.04 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact name="bottom_aft_right" type="BOGEY">
      <location unit="M"> <x> 0.06 </x> <y> 0.03 </y> <z> -0.04 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
    <contact name="bottom_aft_left" type="BOGEY">
      <location unit="M"> <x> 0.06 </x> <y> -0.03 </y> <z> -0.04 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.5 </rolling_friction>
      <spring_coeff unit="N/M"> 3000 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60 </damping_coeff>
    </contact>
  </ground_reactions>

  <system name="motors">
    <!-- Motor constants, read by etasmc_sitl.plant (the inner loop inverts the same table):
         * Thrust table, newtons versus normalized command u (0..1), identical for the four motors.
           Full throttle: T-Motor's bench table for the V2207 V2.0 1950 kV on 4S lists about
           1.2 to 1.4 kgf with 5-inch props; we take 1.30 kgf = 12.75 N. Shape: thrust goes as
           rotor speed squared and an ESC's speed is close to linear in command with a small
           offset, giving T(u) = 12.75 N x (0.15 u + 0.85 u^2) (PX4 calls the 0.85 THR_MDL_FAC);
           tabulated every 0.1. Hover: 8.27 N / 4 = 2.07 N per motor at u = 0.36; thrust to
           weight 6.2, usual for a 5-inch quad.
         * Torque table, newton-metres versus command: 0.0101 m x the thrust table, because
           Q / T = C_P D / (2 pi C_T) with static C_T = 0.12 and C_P = 0.06 (typical 5-inch props,
           UIUC propeller database) and D = 0.127 m; both coefficients are nearly constant at
           zero advance ratio, so the ratio holds over the whole range.
         * Lag time constant 25 ms (c1 = 40 /s): 5-inch motors spin up in 15 to 30 ms on 4S
           (step tests published by FPV testers); PX4's SITL iris uses 12.5 to 25 ms. -->
    <property value="0"> fcs/motor-cmd-norm-0 </property>
    <property value="0"> fcs/motor-cmd-norm-1 </property>
    <property value="0"> fcs/motor-cmd-norm-2 </property>
    <property value="0"> fcs/motor-cmd-norm-3 </property>
    <!-- Rotor (induced) drag: each rotor moving edgewise through the air at v (rotor-plane
         component of the air-relative velocity) feels D = -c T v, c in 1/(m/s) (blade flapping
         and induced drag, Faessler et al. 2018). Summed over the rotors: D = -c T_total v. At
         hover T_total = m g, so the linear drag coefficient is k = c m g. Faessler et al.
         identified drag accelerations of about 0.3 (m/s^2)/(m/s) for a quad of this size: we
         take c m g / m = 0.3 /s, c = 0.3 / 9.81 = 0.0306 s/m, k = 0.0306 x 8.27 = 0.253 N/(m/s) at
         hover. The vertical component is left out (it is a few times smaller). -->
    <property value="0.0306"> aero/rotor-drag-coef-s_m </property>

    <channel name="motor 0 (front right, CCW)">
      <lag_filter name="fcs/motor-out-norm-0">
        <input> fcs/motor-cmd-norm-0 </input>
        <c1> 40 </c1>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </lag_filter>
      <fcs_function name="fcs/motor-thrust-n-0">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-0 </independentVar>
            <tableData>
              0.0   0.000
              0.1   0.300
              0.2   0.816
              0.3   1.549
              0.4   2.499
              0.5   3.666
              0.6   5.049
              0.7   6.649
              0.8   8.466
              0.9  10.500
              1.0  12.750
            </tableData>
          </table>
        </function>
      </fcs_function>
      <fcs_function name="fcs/motor-torque-nm-0">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-0 </independentVar>
            <tableData>
              0.0  0.00000
              0.1  0.00303
              0.2  0.00824
              0.3  0.01564
              0.4  0.02524
              0.5  0.03703
              0.6  0.05099
              0.7  0.06715
              0.8  0.08551
              0.9  0.10605
              1.0  0.12878
            </tableData>
          </table>
        </function>
      </fcs_function>
    </channel>
    <channel name="motor 1 (aft left, CCW)">
      <lag_filter name="fcs/motor-out-norm-1">
        <input> fcs/motor-cmd-norm-1 </input>
        <c1> 40 </c1>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </lag_filter>
      <fcs_function name="fcs/motor-thrust-n-1">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-1 </independentVar>
            <tableData>
              0.0   0.000
              0.1   0.300
              0.2   0.816
              0.3   1.549
              0.4   2.499
              0.5   3.666
              0.6   5.049
              0.7   6.649
              0.8   8.466
              0.9  10.500
              1.0  12.750
            </tableData>
          </table>
        </function>
      </fcs_function>
      <fcs_function name="fcs/motor-torque-nm-1">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-1 </independentVar>
            <tableData>
              0.0  0.00000
              0.1  0.00303
              0.2  0.00824
              0.3  0.01564
              0.4  0.02524
              0.5  0.03703
              0.6  0.05099
              0.7  0.06715
              0.8  0.08551
              0.9  0.10605
              1.0  0.12878
            </tableData>
          </table>
        </function>
      </fcs_function>
    </channel>
    <channel name="motor 2 (front left, CW)">
      <lag_filter name="fcs/motor-out-norm-2">
        <input> fcs/motor-cmd-norm-2 </input>
        <c1> 40 </c1>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </lag_filter>
      <fcs_function name="fcs/motor-thrust-n-2">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-2 </independentVar>
            <tableData>
              0.0   0.000
              0.1   0.300
              0.2   0.816
              0.3   1.549
              0.4   2.499
              0.5   3.666
              0.6   5.049
              0.7   6.649
              0.8   8.466
              0.9  10.500
              1.0  12.750
            </tableData>
          </table>
        </function>
      </fcs_function>
      <fcs_function name="fcs/motor-torque-nm-2">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-2 </independentVar>
            <tableData>
              0.0  0.00000
              0.1  0.00303
              0.2  0.00824
              0.3  0.01564
              0.4  0.02524
              0.5  0.03703
              0.6  0.05099
              0.7  0.06715
              0.8  0.08551
              0.9  0.10605
              1.0  0.12878
            </tableData>
          </table>
        </function>
      </fcs_function>
    </channel>
    <channel name="motor 3 (aft right, CW)">
      <lag_filter name="fcs/motor-out-norm-3">
        <input> fcs/motor-cmd-norm-3 </input>
        <c1> 40 </c1>
        <clipto> <min> 0 </min> <max> 1 </max> </clipto>
      </lag_filter>
      <fcs_function name="fcs/motor-thrust-n-3">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-3 </independentVar>
            <tableData>
              0.0   0.000
              0.1   0.300
              0.2   0.816
              0.3   1.549
              0.4   2.499
              0.5   3.666
              0.6   5.049
              0.7   6.649
              0.8   8.466
              0.9  10.500
              1.0  12.750
            </tableData>
          </table>
        </function>
      </fcs_function>
      <fcs_function name="fcs/motor-torque-nm-3">
        <function>
          <table>
            <independentVar lookup="row"> fcs/motor-out-norm-3 </independentVar>
            <tableData>
              0.0  0.00000
              0.1  0.00303
              0.2  0.00824
              0.3  0.01564
              0.4  0.02524
              0.5  0.03703
              0.6  0.05099
              0.7  0.06715
              0.8  0.08551
              0.9  0.10605
              1.0  0.12878
            </tableData>
          </table>
        </function>
      </fcs_function>
    </channel>
    <channel name="sums">
      <fcs_function name="fcs/thrust-total-n">
        <function>
          <sum>
            <property> fcs/motor-thrust-n-0 </property>
            <property> fcs/motor-thrust-n-1 </property>
            <property> fcs/motor-thrust-n-2 </property>
            <property> fcs/motor-thrust-n-3 </property>
          </sum>
        </function>
      </fcs_function>
      <!-- yaw reaction torque: + for motors 0, 1; - for 2, 3 (N m) -->
      <fcs_function name="fcs/yaw-moment-nm">
        <function>
          <product>
            <value> 1 </value>
            <difference>
              <sum>
                <property> fcs/motor-torque-nm-0 </property>
                <property> fcs/motor-torque-nm-1 </property>
              </sum>
              <sum>
                <property> fcs/motor-torque-nm-2 </property>
                <property> fcs/motor-torque-nm-3 </property>
              </sum>
            </difference>
          </product>
        </function>
      </fcs_function>
      <!-- rotor drag in body x and y, newtons: -c T_total v_air (velocities/*-aero-fps include
           the wind and JSBSim's turbulence; 0.3048 converts ft/s to m/s) -->
      <fcs_function name="aero/rotor-drag-x-n">
        <function>
          <product>
            <value> -0.3048 </value>
            <property> aero/rotor-drag-coef-s_m </property>
            <property> fcs/thrust-total-n </property>
            <property> velocities/u-aero-fps </property>
          </product>
        </function>
      </fcs_function>
      <fcs_function name="aero/rotor-drag-y-n">
        <function>
          <product>
            <value> -0.3048 </value>
            <property> aero/rotor-drag-coef-s_m </property>
            <property> fcs/thrust-total-n </property>
            <property> velocities/v-aero-fps </property>
          </product>
        </function>
      </fcs_function>
    </channel>
  </system>

  <external_reactions>
    <!-- Rotors in the plane of the CG, 125 mm from the centre along the diagonals:
         x = y = 0.125 / sqrt(2) = 0.0884 m. Thrust points up (body -z). 0.224809 lbf per N. -->
    <force name="thrust-0" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> fcs/motor-thrust-n-0 </property> </product> </function>
      <location unit="M"> <x> -0.0884 </x> <y> 0.0884 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="thrust-1" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> fcs/motor-thrust-n-1 </property> </product> </function>
      <location unit="M"> <x> 0.0884 </x> <y> -0.0884 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="thrust-2" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> fcs/motor-thrust-n-2 </property> </product> </function>
      <location unit="M"> <x> -0.0884 </x> <y> -0.0884 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <force name="thrust-3" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> fcs/motor-thrust-n-3 </property> </product> </function>
      <location unit="M"> <x> 0.0884 </x> <y> 0.0884 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 0 </y> <z> -1 </z> </direction>
    </force>
    <!-- 0.737562 lbf ft per N m -->
    <moment name="yaw-reaction" frame="BODY">
      <function> <product> <value> 0.737562 </value> <property> fcs/yaw-moment-nm </property> </product> </function>
      <direction> <x> 0 </x> <y> 0 </y> <z> 1 </z> </direction>
    </moment>
    <force name="rotor-drag-x" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> aero/rotor-drag-x-n </property> </product> </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
    <force name="rotor-drag-y" frame="BODY">
      <function> <product> <value> 0.224809 </value> <property> aero/rotor-drag-y-n </property> </product> </function>
      <location unit="M"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 0 </x> <y> 1 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <aerodynamics>
    <!-- Body drag of the airframe, a bluff body: D = qbar S CD along the relative wind, CD = 1.0
         (blunt boxes and cylinders, 0.8 to 1.2). At 3 m/s it is 0.02 N against the rotor drag's
         0.76 N: small, but it is what JSBSim's F450 has and it keeps high speeds honest. -->
    <axis name="DRAG">
      <function name="aero/force/drag_body">
        <product>
          <property> aero/qbar-area </property>
          <value> 1.0 </value>
        </product>
      </function>
    </axis>
  </aerodynamics>

</fdm_config>
