"""Converters from raw data to vt dataset files, and the raw writers the simulator uses.

* :mod:`vtdata.convert.ycbusr`: the YCBUSR release layout (``samples.csv`` + images);
* :mod:`vtdata.convert.ros2`: ROS 2 robot logs in MCAP (camera, F/T, XELA tactile, events),
  with :mod:`~vtdata.convert.ros2_writer` (logs from a dataset), :mod:`~vtdata.convert.ros2_align`
  (slicing streams by trial), :mod:`~vtdata.convert.ros2_messages` (message definitions and
  decoding) and :mod:`~vtdata.convert.ros2_layout` (topics and defaults);
* :mod:`vtdata.convert.calibration`: XELA counts to newtons;
* :mod:`vtdata.convert.imaging`: the image rule both converters share (centred square crop or
  stretch, then area resize), point and angle mapping, area preimages.
"""
