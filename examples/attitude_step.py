"""Fly a 10° roll step on Kestrel SITL (start `sitl up` first), then land. pymavlink only."""
import math, sys, time
from pymavlink import mavutil

m = mavutil.mavlink_connection(sys.argv[1] if len(sys.argv) > 1 else "udpin:0.0.0.0:14540")
m.wait_heartbeat()
m.set_mode("GUIDED_NOGPS")
m.arducopter_arm()
m.motors_armed_wait()

def fly(seconds, roll_deg, thrust):  # thrust is a climb rate here: 0.5 holds height
    q = [math.cos(math.radians(roll_deg) / 2), math.sin(math.radians(roll_deg) / 2), 0, 0]
    for _ in range(int(seconds * 20)):
        m.mav.set_attitude_target_send(0, m.target_system, 1, 0b111, q, 0, 0, 0, thrust)
        if a := m.recv_match(type="ATTITUDE", blocking=True, timeout=0.05):
            print(f"t {a.time_boot_ms / 1000:6.2f} s   roll {math.degrees(a.roll):6.2f}°")

fly(3, 0, 0.8), fly(2, 10, 0.5), fly(2, 0, 0.5)  # climb, lean right, level
m.set_mode("LAND")
m.motors_disarmed_wait()
