_name_: pybullet_panda
renderer: tiny  # tiny: pybullet's CPU TinyRenderer (deterministic); egl: hardware OpenGL through pybullet's EGL plugin
time_step: 0.004166666666666667  # physics time step in seconds (1/240), fixed so episodes are deterministic
solver_iterations: 100  # constraint solver iterations per step (more holds grasps stiffer)
image_size: [480, 360]  # [width, height] of the overhead RGB-D camera in pixels
camera_height: 1.2  # overhead camera height above the table top (metres), looking straight down
fov: 35.0  # its vertical field of view (degrees)
shadows: true  # render shadows (about twice the render time with tiny)
wrist_camera: false  # also render the camera on the hand before each grasp (kept with the rollout)
wrist_image_size: [160, 120]  # [width, height] of the wrist camera
base: [-0.52, 0.0, 0.0]  # [x, y, z] of the robot's base; the table is centred at the origin, its top at z = 0
reach: [0.25, 0.78]  # [near, far] distance from the base (metres) the hand reaches straight down to the table
gripper_force: 40.0  # squeezing force of the fingers (N)
gripper_speed: 0.1  # finger speed (m/s)
finger_friction: 1.5  # lateral friction of the finger pads
object_friction: 1.0  # lateral friction of the objects and the table
object_mass: 0.15  # mass given to every object (kg), whatever its asset says
rolling_friction: 0.002  # rolling and spinning friction of objects (balls and lying cylinders stay put)
approach_speed: 0.15  # hand speed descending to grasp or place, and lifting (m/s)
transit_speed: 0.5  # hand speed between pick and place at the safe height (m/s)
safe_height: 0.25  # height of transit moves above the table (metres)
video_size: [320, 240]  # [width, height] of the rollout video (record=true)
video_every: 48  # physics steps between video frames (48 = 5 frames per simulated second)
grasp: antipodal  # antipodal: top-down grasps from depth and the object's mask (no learning); ggcnn: GG-CNN
ggcnn_weights: null  # grasp=ggcnn: path of a GG-CNN state dict (.pt, .pth or .safetensors), e.g. the authors' ggcnn_epoch_23_cornell_statedict.pt
device: ${device}  # where GG-CNN runs (auto, cpu, cuda, cuda:N, mps); the simulation itself runs on the CPU
move_time_limit: 30.0  # longest arm move (simulated seconds); a longer move, or one to a non-finite or unreachable target, fails and the episode records it
