"""Hardware in the loop: the simulator in its own process on the wall clock, acting as the car
on the car's own transports (the ADS-DV VCU, RES and PCAN-GPS on a python-can bus, the GNSS
receiver on a pseudo-terminal, the stereo camera as an MJPEG stream over HTTP), so that
``fsactors start --hardware car --car configs/cars/hil.yaml`` drives it with the real drivers
and nothing else shared. Its referee writes ``hil_report.json``."""
