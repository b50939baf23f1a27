//! The tuning simulation's files (paper §III.A): a Gazebo SDF model of the assembled drone in the
//! shape of PX4's Gazebo-classic models (a base link with the whole drone's inertial, an IMU link
//! on a locked revolute joint, one link and revolute joint per rotor, `libgazebo_motor_model.so`
//! plugin elements and a `libgazebo_mavlink_interface.so` element with a velocity channel per
//! rotor), its `model.config`, and a ROS (1) launch file that starts Gazebo, PX4 SITL and the
//! tuning node.
//!
//! Gazebo's frames are FLU (x forward, y left, z up); the model's origin is the IMU. A point
//! (x, y, z) FRD is (x, −y, −z) FLU, an inertia tensor keeps its diagonal and flips the sign of
//! its xy and xz products. The base link carries the whole drone minus the rotor links, with its
//! centre of mass and inertia chosen so the total equals the planner's exactly.
//!
//! Known limit: the launch file names the paper's tuning node (`parcel_drone_tuning`), which is
//! not part of parcelgcs; parcelgcs's own tuner runs in its built-in simulator.

use std::fmt::Write as _;

use nalgebra::{Matrix3, Vector3};

use crate::generator::Plan;
use crate::vehicle::Spin;

/// Rotor drag and rolling moment coefficients of PX4's Gazebo Iris model.
const ROTOR_DRAG_COEFFICIENT: f64 = 0.000175;
const ROLLING_MOMENT_COEFFICIENT: f64 = 1e-6;
/// PX4's Gazebo models slow the visual rotor joints down tenfold (`rotorVelocitySlowdownSim`).
const ROTOR_VELOCITY_SLOWDOWN_SIM: f64 = 10.0;
/// The rotor link's inertia about its blade axis over that about its spin axis: PX4's Iris rotor
/// (ixx 9.75e-7, izz 2.74e-4), a thin blade.
const ROTOR_IXX_OVER_IZZ: f64 = 9.75e-7 / 2.74e-4;

/// PX4's IMU link: 15 g, 1e-5 kg·m² about each axis, at the model origin (the IMU).
const IMU_MASS_KG: f64 = 0.015;
const IMU_INERTIA_KG_M2: f64 = 1e-5;

/// The model's name: `parcel_drone_pd<N>`.
pub fn model_name(plan: &Plan) -> String {
    format!("parcel_drone_pd{}", plan.modules())
}

fn flu(v: &Vector3<f64>) -> Vector3<f64> {
    Vector3::new(v.x, -v.y, -v.z)
}

fn flu_inertia(i: &Matrix3<f64>) -> Matrix3<f64> {
    let r = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0));
    r * i * r
}

fn parallel_axis(m: f64, d: &Vector3<f64>) -> Matrix3<f64> {
    (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * m
}

fn inertial(out: &mut String, indent: &str, mass: f64, pose: &Vector3<f64>, i: &Matrix3<f64>) {
    let _ = writeln!(
        out,
        "{indent}<inertial>\n{indent}  <pose>{:.6} {:.6} {:.6} 0 0 0</pose>\n{indent}  <mass>{:.6}</mass>\n\
         {indent}  <inertia>\n{indent}    <ixx>{:.9}</ixx>\n{indent}    <ixy>{:.9}</ixy>\n{indent}    <ixz>{:.9}</ixz>\n\
         {indent}    <iyy>{:.9}</iyy>\n{indent}    <iyz>{:.9}</iyz>\n{indent}    <izz>{:.9}</izz>\n{indent}  </inertia>\n{indent}</inertial>",
        pose.x,
        pose.y,
        pose.z,
        mass,
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)]
    );
}

fn box_visual(out: &mut String, name: &str, pose: &Vector3<f64>, size: [f64; 3], colour: &str) {
    let _ = writeln!(
        out,
        "      <visual name='{name}'>\n        <pose>{:.6} {:.6} {:.6} 0 0 0</pose>\n        <geometry>\n          <box>\n            <size>{:.6} {:.6} {:.6}</size>\n          </box>\n        </geometry>\n        <material>\n          <ambient>{colour}</ambient>\n          <diffuse>{colour}</diffuse>\n        </material>\n      </visual>",
        pose.x, pose.y, pose.z, size[0], size[1], size[2]
    );
}

/// `model.sdf`.
pub fn sdf(plan: &Plan) -> String {
    let p = &plan.catalog.propulsion;
    let c = &plan.catalog.central;
    let name = model_name(plan);
    let n = plan.modules();
    let total_cog = plan.mass.cog_m;
    let rotor_izz = p.rotor_izz_kg_m2;
    let rotor_i = Matrix3::from_diagonal(&Vector3::new(
        rotor_izz * ROTOR_IXX_OVER_IZZ,
        rotor_izz,
        rotor_izz,
    ));
    let m_r = p.rotor_mass_kg;
    // The base link: the total minus the rotor and IMU links, so that base + rotors + IMU is the
    // planner's drone exactly (FRD). The IMU link sits at the origin.
    let base_mass = plan.mass.mass_kg - n as f64 * m_r - IMU_MASS_KG;
    let rotor_sum: Vector3<f64> = plan
        .layout
        .modules
        .iter()
        .fold(Vector3::zeros(), |a, m| a + m.hub_m * m_r);
    let base_cog = (total_cog * plan.mass.mass_kg - rotor_sum) / base_mass;
    let mut base_i = plan.mass.inertia_kg_m2
        - parallel_axis(base_mass, &(base_cog - total_cog))
        - Matrix3::identity() * IMU_INERTIA_KG_M2
        - parallel_axis(IMU_MASS_KG, &(-total_cog));
    for m in &plan.layout.modules {
        base_i -= rotor_i + parallel_axis(m_r, &(m.hub_m - total_cog));
    }

    // The parcel's geometric centre, below the IMU by half the central module and half the
    // parcel (FRD).
    let parcel_centre = Vector3::new(0.0, 0.0, c.height_m / 2.0 + plan.parcel.height_m / 2.0);
    let max_rot = p.max_rot_velocity_rad_s();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "<?xml version='1.0'?>\n<!-- Parcel drone with {n} propulsion modules, generated by parcelgcs. Frames: FLU, origin at the IMU. -->\n<sdf version='1.7'>\n  <model name='{name}'>\n    <link name='base_link'>"
    );
    inertial(
        &mut out,
        "      ",
        base_mass,
        &flu(&base_cog),
        &flu_inertia(&base_i),
    );
    let pc = flu(&parcel_centre);
    let (pl, pw, ph) = (
        plan.parcel.length_m,
        plan.parcel.width_m,
        plan.parcel.height_m,
    );
    let _ = writeln!(
        out,
        "      <collision name='parcel_collision'>\n        <pose>{:.6} {:.6} {:.6} 0 0 0</pose>\n        <geometry>\n          <box>\n            <size>{pl:.6} {pw:.6} {ph:.6}</size>\n          </box>\n        </geometry>\n      </collision>",
        pc.x, pc.y, pc.z
    );
    box_visual(
        &mut out,
        "parcel_visual",
        &pc,
        [pl, pw, ph],
        "0.8 0.7 0.5 1",
    );
    box_visual(
        &mut out,
        "central_module_visual",
        &Vector3::zeros(),
        [c.length_m, c.width_m, c.height_m],
        "0.2 0.2 0.2 1",
    );
    for m in &plan.layout.modules {
        box_visual(
            &mut out,
            &format!("module_{}_visual", m.motor),
            &flu(&m.com_m),
            [0.05, 0.05, 0.06],
            "0.3 0.3 0.3 1",
        );
    }
    let _ = writeln!(out, "    </link>");
    // The IMU link on a locked revolute joint, as PX4's models do (a fixed joint would be
    // merged away by Gazebo classic and the IMU plugin would lose its link).
    let _ = writeln!(
        out,
        "    <joint name='imu_joint' type='revolute'>\n      <pose relative_to='base_link'>0 0 0 0 0 0</pose>\n      <parent>base_link</parent>\n      <child>imu_link</child>\n      <axis>\n        <xyz>1 0 0</xyz>\n        <limit>\n          <lower>0</lower>\n          <upper>0</upper>\n          <effort>0</effort>\n          <velocity>0</velocity>\n        </limit>\n      </axis>\n    </joint>\n    <link name='imu_link'>\n      <pose relative_to='imu_joint'>0 0 0 0 0 0</pose>"
    );
    inertial(
        &mut out,
        "      ",
        IMU_MASS_KG,
        &Vector3::zeros(),
        &(Matrix3::identity() * IMU_INERTIA_KG_M2),
    );
    let _ = writeln!(out, "    </link>");
    let radius = p.prop_diameter_m / 2.0;
    for (i, m) in plan.layout.modules.iter().enumerate() {
        let h = flu(&m.hub_m);
        let colour = match m.spin {
            Spin::Cw => "0.1 0.7 0.2 1",
            Spin::Ccw => "0.1 0.7 0.8 1",
        };
        let _ = writeln!(
            out,
            "    <joint name='rotor_{i}_joint' type='revolute'>\n      <pose relative_to='base_link'>{:.6} {:.6} {:.6} 0 0 0</pose>\n      <parent>base_link</parent>\n      <child>rotor_{i}</child>\n      <axis>\n        <xyz>0 0 1</xyz>\n        <limit>\n          <lower>-1e+16</lower>\n          <upper>1e+16</upper>\n        </limit>\n      </axis>\n    </joint>\n    <link name='rotor_{i}'>\n      <pose relative_to='rotor_{i}_joint'>0 0 0 0 0 0</pose>",
            h.x, h.y, h.z
        );
        inertial(&mut out, "      ", m_r, &Vector3::zeros(), &rotor_i);
        let _ = writeln!(
            out,
            "      <collision name='rotor_{i}_collision'>\n        <geometry>\n          <cylinder>\n            <length>0.005</length>\n            <radius>{radius:.6}</radius>\n          </cylinder>\n        </geometry>\n      </collision>\n      <visual name='rotor_{i}_visual'>\n        <geometry>\n          <cylinder>\n            <length>0.005</length>\n            <radius>{radius:.6}</radius>\n          </cylinder>\n        </geometry>\n        <material>\n          <ambient>{colour}</ambient>\n          <diffuse>{colour}</diffuse>\n        </material>\n      </visual>\n    </link>"
        );
    }
    let _ = writeln!(
        out,
        "    <plugin name='multirotor_base' filename='libgazebo_multirotor_base_plugin.so'>\n      <robotNamespace/>\n      <linkName>base_link</linkName>\n      <rotorVelocitySlowdownSim>{ROTOR_VELOCITY_SLOWDOWN_SIM}</rotorVelocitySlowdownSim>\n    </plugin>"
    );
    for (i, m) in plan.layout.modules.iter().enumerate() {
        let dir = match m.spin {
            Spin::Cw => "cw",
            Spin::Ccw => "ccw",
        };
        let _ = writeln!(
            out,
            "    <plugin name='motor_{i}_model' filename='libgazebo_motor_model.so'>\n      <robotNamespace/>\n      <jointName>rotor_{i}_joint</jointName>\n      <linkName>rotor_{i}</linkName>\n      <turningDirection>{dir}</turningDirection>\n      <timeConstantUp>{}</timeConstantUp>\n      <timeConstantDown>{}</timeConstantDown>\n      <maxRotVelocity>{max_rot:.1}</maxRotVelocity>\n      <motorConstant>{:e}</motorConstant>\n      <momentConstant>{}</momentConstant>\n      <commandSubTopic>/gazebo/command/motor_speed</commandSubTopic>\n      <motorNumber>{i}</motorNumber>\n      <rotorDragCoefficient>{ROTOR_DRAG_COEFFICIENT}</rotorDragCoefficient>\n      <rollingMomentCoefficient>{ROLLING_MOMENT_COEFFICIENT:e}</rollingMomentCoefficient>\n      <motorSpeedPubTopic>/motor_speed/{i}</motorSpeedPubTopic>\n      <rotorVelocitySlowdownSim>{ROTOR_VELOCITY_SLOWDOWN_SIM}</rotorVelocitySlowdownSim>\n    </plugin>",
            p.time_constant_up_s, p.time_constant_down_s, p.ct_n_per_rad2_s2, p.km_m
        );
    }
    let _ = writeln!(
        out,
        "    <plugin name='groundtruth_plugin' filename='libgazebo_groundtruth_plugin.so'>\n      <robotNamespace/>\n    </plugin>\n    <plugin name='magnetometer_plugin' filename='libgazebo_magnetometer_plugin.so'>\n      <robotNamespace/>\n      <pubRate>100</pubRate>\n      <noiseDensity>0.0004</noiseDensity>\n      <randomWalk>6.4e-06</randomWalk>\n      <biasCorrelationTime>600</biasCorrelationTime>\n      <magTopic>/mag</magTopic>\n    </plugin>\n    <plugin name='barometer_plugin' filename='libgazebo_barometer_plugin.so'>\n      <robotNamespace/>\n      <pubRate>50</pubRate>\n      <baroTopic>/baro</baroTopic>\n    </plugin>\n    <plugin name='mavlink_interface' filename='libgazebo_mavlink_interface.so'>\n      <robotNamespace/>\n      <imuSubTopic>/imu</imuSubTopic>\n      <magSubTopic>/mag</magSubTopic>\n      <baroSubTopic>/baro</baroSubTopic>\n      <mavlink_addr>INADDR_ANY</mavlink_addr>\n      <mavlink_tcp_port>4560</mavlink_tcp_port>\n      <mavlink_udp_port>14560</mavlink_udp_port>\n      <serialEnabled>0</serialEnabled>\n      <enable_lockstep>1</enable_lockstep>\n      <use_tcp>1</use_tcp>\n      <motorSpeedCommandPubTopic>/gazebo/command/motor_speed</motorSpeedCommandPubTopic>\n      <control_channels>"
    );
    for i in 0..n {
        let _ = writeln!(
            out,
            "        <channel name='rotor{}'>\n          <input_index>{i}</input_index>\n          <input_offset>0</input_offset>\n          <input_scaling>{max_rot:.1}</input_scaling>\n          <zero_position_disarmed>0</zero_position_disarmed>\n          <zero_position_armed>100</zero_position_armed>\n          <joint_control_type>velocity</joint_control_type>\n        </channel>",
            i + 1
        );
    }
    let _ = writeln!(
        out,
        "      </control_channels>\n    </plugin>\n    <plugin name='imu_plugin' filename='libgazebo_imu_plugin.so'>\n      <robotNamespace/>\n      <linkName>imu_link</linkName>\n      <imuTopic>/imu</imuTopic>\n      <gyroscopeNoiseDensity>0.00018665</gyroscopeNoiseDensity>\n      <gyroscopeRandomWalk>3.8785e-05</gyroscopeRandomWalk>\n      <gyroscopeBiasCorrelationTime>1000.0</gyroscopeBiasCorrelationTime>\n      <gyroscopeTurnOnBiasSigma>0.0087</gyroscopeTurnOnBiasSigma>\n      <accelerometerNoiseDensity>0.00186</accelerometerNoiseDensity>\n      <accelerometerRandomWalk>0.006</accelerometerRandomWalk>\n      <accelerometerBiasCorrelationTime>300.0</accelerometerBiasCorrelationTime>\n      <accelerometerTurnOnBiasSigma>0.196</accelerometerTurnOnBiasSigma>\n    </plugin>\n    <static>0</static>\n  </model>\n</sdf>"
    );
    out
}

/// `model.config`, so Gazebo finds the model in a model path.
pub fn model_config(plan: &Plan) -> String {
    format!(
        "<?xml version='1.0'?>\n<model>\n  <name>{}</name>\n  <version>1.0</version>\n  <sdf version='1.7'>model.sdf</sdf>\n  <author>\n    <name>parcelgcs</name>\n  </author>\n  <description>Parcel drone with {} propulsion modules on a {:.2} x {:.2} x {:.2} m parcel.</description>\n</model>\n",
        model_name(plan),
        plan.modules(),
        plan.parcel.length_m,
        plan.parcel.width_m,
        plan.parcel.height_m
    )
}

/// `tuning.launch`: Gazebo with the model, PX4 SITL, and the Ziegler–Nichols tuning node on the
/// one-axis rig (paper §III.A, Fig. 8).
pub fn launch_file(plan: &Plan) -> String {
    let name = model_name(plan);
    let i = &plan.mass.inertia_kg_m2;
    format!(
        r#"<?xml version="1.0"?>
<!-- Tuning simulation for {name} (paper §III.A): Gazebo with the drone on the one-axis test rig,
     PX4 SITL, and the Ziegler-Nichols tuning node. Generated by parcelgcs.
     Run: roslaunch tuning.launch rig_axis:=roll   (then rig_axis:=pitch) -->
<launch>
  <arg name="vehicle" default="{name}"/>
  <arg name="sdf" default="$(dirname)/model.sdf"/>
  <arg name="rig_axis" default="roll"/>
  <arg name="gui" default="false"/>
  <arg name="px4_dir" default="$(find px4)"/>
  <env name="PX4_SIM_MODEL" value="$(arg vehicle)"/>
  <env name="PX4_ESTIMATOR" value="ekf2"/>
  <env name="GAZEBO_MODEL_PATH" value="$(dirname)/..:$(optenv GAZEBO_MODEL_PATH)"/>

  <param name="parcel_drone/modules" value="{modules}"/>
  <param name="parcel_drone/mass_kg" value="{mass:.6}"/>
  <param name="parcel_drone/parcel_mass_kg" value="{pmass:.6}"/>
  <param name="parcel_drone/ixx_kg_m2" value="{ixx:.9}"/>
  <param name="parcel_drone/iyy_kg_m2" value="{iyy:.9}"/>
  <param name="parcel_drone/izz_kg_m2" value="{izz:.9}"/>
  <param name="parcel_drone/hover_throttle" value="{hover:.6}"/>

  <include file="$(find gazebo_ros)/launch/empty_world.launch">
    <arg name="gui" value="$(arg gui)"/>
    <arg name="paused" value="false"/>
    <arg name="use_sim_time" value="true"/>
  </include>

  <node name="sitl" pkg="px4" type="px4" output="screen" required="true"
        args="$(arg px4_dir)/build/px4_sitl_default/etc -s etc/init.d-posix/rcS -i 0 -w sitl_$(arg vehicle)"/>

  <node name="spawn_model" pkg="gazebo_ros" type="spawn_model" output="screen"
        args="-sdf -file $(arg sdf) -model $(arg vehicle) -x 0 -y 0 -z 1.0"/>

  <node name="tuner" pkg="parcel_drone_tuning" type="ziegler_nichols.py" output="screen" required="true">
    <param name="axis" value="$(arg rig_axis)"/>
    <param name="model" value="$(arg vehicle)"/>
    <param name="start_gain" value="0.0"/>
  </node>
</launch>
"#,
        modules = plan.modules(),
        mass = plan.mass.mass_kg,
        pmass = plan.parcel.mass_kg,
        ixx = i[(0, 0)],
        iyy = i[(1, 1)],
        izz = i[(2, 2)],
        hover = plan.hover_throttle.first().copied().unwrap_or(0.0),
    )
}
