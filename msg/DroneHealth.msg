# One drone's link, battery and control state, from the crazyflie node on /cf<id>/health
# (published at ~health_rate_hz and at once on every health event). Ages are -1 before the first sample.
uint8 BATTERY_OK=0
uint8 BATTERY_LOW=1
uint8 BATTERY_CRITICAL=2

Header header
string name                  # cf<id>
string uri
string link_state            # up | dead (watchdog: no packets) | lost (cflib) | failed | connecting | disconnected
bool link_up
float32 last_packet_age_s
float32 battery_v
uint8 battery_state          # BATTERY_*
int8 pm_state                # firmware pm.state (0 battery, 1 charging, 2 charged, 3 low power, 4 shutdown), -1 unknown
int32 supervisor_info        # firmware supervisor.info bitfield (bit 4 flying, 6 locked, 7 crashed), -1 unknown
bool flying
string flight_mode           # idle takeoff hover streaming hold landing stopped
float32 setpoint_age_s       # since the last streamed setpoint was received
float32 extpos_age_s         # since the last mocap pose was received
string vibration_mode        # modified (vibro.freq of the modified firmware) | firmware (stock tone) | gated (stock, host gating) | off | unavailable
float32 vibration_freq_hz
string vibration_actuator    # found at connect: modified (dandelion firmware, vibro.freq) | stock (buzzer deck sound.*) | none | "" (not connected yet)
string health                # one word: ok | link_dead | link_lost | link_failed | stopped | battery_low | ...
string last_event            # the latest health event, "<kind>: <message>"
