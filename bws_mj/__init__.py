"""bws-mj: control design checks for a dynamic body-weight-support device.

The device and its controllers come from Gembalczyk, Gierlak and Duda, "Control System
Design of an Underactuated Dynamic Body Weight Support System Using Its Stability",
Sensors 2021, 21, 5051.
"""

__version__ = "0.1.0"
