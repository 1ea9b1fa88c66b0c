"""The plant's interface without ROS: the table of its topics (`table`) and the CDR layouts of its
fixed-shape messages (`cdr`)."""
