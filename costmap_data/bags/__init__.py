"""Reading ROS1 bags, rosbag2 folders and MCAP files: discovery, reading, topic roles, images, info, extract.

The public entry points are :func:`costmap_data.bags.discover.discover`, :func:`costmap_data.bags.info.bag_info`
and the stage :func:`costmap_data.bags.extract.extract`. Heavy modules (cv2, h5py) are imported only by the
modules that need them, so importing this package stays cheap.
"""
