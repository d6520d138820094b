workpiece_id: A
description: 30 nut-plate groups (pilot 4.8 mm, rivet holes 3.3 mm countersunk 100 deg to 0.8 mm nominal depth) on a 1500
  mm panel
panel:
  length_mm: 1500.0
  width_mm: 100.0
  thickness_mm: 3.0
holes:
- hole_id: A-G01-L
  x_mm: 16.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G01-P
  x_mm: 25.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G01-R
  x_mm: 33.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G02-L
  x_mm: 66.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G02-P
  x_mm: 75.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G02-R
  x_mm: 83.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G03-L
  x_mm: 116.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G03-P
  x_mm: 125.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G03-R
  x_mm: 133.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G04-L
  x_mm: 166.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G04-P
  x_mm: 175.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G04-R
  x_mm: 183.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G05-L
  x_mm: 216.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G05-P
  x_mm: 225.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G05-R
  x_mm: 233.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G06-L
  x_mm: 266.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G06-P
  x_mm: 275.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G06-R
  x_mm: 283.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G07-L
  x_mm: 316.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G07-P
  x_mm: 325.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G07-R
  x_mm: 333.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G08-L
  x_mm: 366.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G08-P
  x_mm: 375.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G08-R
  x_mm: 383.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G09-L
  x_mm: 416.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G09-P
  x_mm: 425.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G09-R
  x_mm: 433.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G10-L
  x_mm: 466.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G10-P
  x_mm: 475.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G10-R
  x_mm: 483.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G11-L
  x_mm: 516.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G11-P
  x_mm: 525.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G11-R
  x_mm: 533.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G12-L
  x_mm: 566.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G12-P
  x_mm: 575.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G12-R
  x_mm: 583.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G13-L
  x_mm: 616.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G13-P
  x_mm: 625.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G13-R
  x_mm: 633.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G14-L
  x_mm: 666.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G14-P
  x_mm: 675.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G14-R
  x_mm: 683.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G15-L
  x_mm: 716.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G15-P
  x_mm: 725.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G15-R
  x_mm: 733.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G16-L
  x_mm: 766.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G16-P
  x_mm: 775.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G16-R
  x_mm: 783.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G17-L
  x_mm: 816.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G17-P
  x_mm: 825.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G17-R
  x_mm: 833.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G18-L
  x_mm: 866.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G18-P
  x_mm: 875.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G18-R
  x_mm: 883.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G19-L
  x_mm: 916.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G19-P
  x_mm: 925.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G19-R
  x_mm: 933.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G20-L
  x_mm: 966.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G20-P
  x_mm: 975.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G20-R
  x_mm: 983.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G21-L
  x_mm: 1016.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G21-P
  x_mm: 1025.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G21-R
  x_mm: 1033.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G22-L
  x_mm: 1066.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G22-P
  x_mm: 1075.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G22-R
  x_mm: 1083.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G23-L
  x_mm: 1116.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G23-P
  x_mm: 1125.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G23-R
  x_mm: 1133.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G24-L
  x_mm: 1166.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G24-P
  x_mm: 1175.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G24-R
  x_mm: 1183.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G25-L
  x_mm: 1216.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G25-P
  x_mm: 1225.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G25-R
  x_mm: 1233.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G26-L
  x_mm: 1266.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G26-P
  x_mm: 1275.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G26-R
  x_mm: 1283.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G27-L
  x_mm: 1316.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G27-P
  x_mm: 1325.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G27-R
  x_mm: 1333.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G28-L
  x_mm: 1366.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G28-P
  x_mm: 1375.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G28-R
  x_mm: 1383.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G29-L
  x_mm: 1416.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G29-P
  x_mm: 1425.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G29-R
  x_mm: 1433.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G30-L
  x_mm: 1466.25
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G30-P
  x_mm: 1475.0
  y_mm: 50.0
  through_diameter_mm: 4.8
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: A-G30-R
  x_mm: 1483.75
  y_mm: 50.0
  through_diameter_mm: 3.3
  countersink_outer_diameter_mm: 5.2068
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
