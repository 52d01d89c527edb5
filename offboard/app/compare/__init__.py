"""``offboard compare``: our flight log beside PX4's ULog."""
