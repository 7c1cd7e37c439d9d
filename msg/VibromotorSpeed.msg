# The simulated vibromotors' speed (on /sim/vibromotor): one sample per drone every physics tick (500 Hz),
# sent in batches. Sample k of drone d is speed[k * len(drones) + d], taken at header.stamp + sample_offset_s[k].
Header header                 # stamp: ROS time of the batch's first sample
string[] drones               # cf<id>, in the order of each sample's values
float32[] sample_offset_s     # per sample: seconds after header.stamp
float32[] speed               # fraction of rated speed (|speed| vibrates; < 0 only while braking reverses it)
float32[] amplitude_g         # vibration amplitude: rated_amplitude_g * speed^2
float32 rated_speed_rpm       # the motor type's rated speed (vibration frequency = |speed| * rpm / 60)
string motor_type             # name in config/vibromotors.yaml
float32 felt_threshold        # fraction of rated speed at which /sim/felt reports onset / offset
