workpiece_id: B
description: 30 nut-plate groups (pilot 4.2 mm, rivet holes 2.5 mm countersunk 100 deg to 0.55 mm nominal depth) on a 1500
  mm panel
panel:
  length_mm: 1500.0
  width_mm: 100.0
  thickness_mm: 3.0
holes:
- hole_id: B-G01-L
  x_mm: 18.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G01-P
  x_mm: 25.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G01-R
  x_mm: 31.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G02-L
  x_mm: 68.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G02-P
  x_mm: 75.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G02-R
  x_mm: 81.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G03-L
  x_mm: 118.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G03-P
  x_mm: 125.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G03-R
  x_mm: 131.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G04-L
  x_mm: 168.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G04-P
  x_mm: 175.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G04-R
  x_mm: 181.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G05-L
  x_mm: 218.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G05-P
  x_mm: 225.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G05-R
  x_mm: 231.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G06-L
  x_mm: 268.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G06-P
  x_mm: 275.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G06-R
  x_mm: 281.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G07-L
  x_mm: 318.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G07-P
  x_mm: 325.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G07-R
  x_mm: 331.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G08-L
  x_mm: 368.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G08-P
  x_mm: 375.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G08-R
  x_mm: 381.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G09-L
  x_mm: 418.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G09-P
  x_mm: 425.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G09-R
  x_mm: 431.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G10-L
  x_mm: 468.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G10-P
  x_mm: 475.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G10-R
  x_mm: 481.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G11-L
  x_mm: 518.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G11-P
  x_mm: 525.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G11-R
  x_mm: 531.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G12-L
  x_mm: 568.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G12-P
  x_mm: 575.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G12-R
  x_mm: 581.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G13-L
  x_mm: 618.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G13-P
  x_mm: 625.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G13-R
  x_mm: 631.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G14-L
  x_mm: 668.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G14-P
  x_mm: 675.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G14-R
  x_mm: 681.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G15-L
  x_mm: 718.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G15-P
  x_mm: 725.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G15-R
  x_mm: 731.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G16-L
  x_mm: 768.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G16-P
  x_mm: 775.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G16-R
  x_mm: 781.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G17-L
  x_mm: 818.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G17-P
  x_mm: 825.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G17-R
  x_mm: 831.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G18-L
  x_mm: 868.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G18-P
  x_mm: 875.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G18-R
  x_mm: 881.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G19-L
  x_mm: 918.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G19-P
  x_mm: 925.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G19-R
  x_mm: 931.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G20-L
  x_mm: 968.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G20-P
  x_mm: 975.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G20-R
  x_mm: 981.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G21-L
  x_mm: 1018.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G21-P
  x_mm: 1025.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G21-R
  x_mm: 1031.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G22-L
  x_mm: 1068.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G22-P
  x_mm: 1075.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G22-R
  x_mm: 1081.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G23-L
  x_mm: 1118.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G23-P
  x_mm: 1125.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G23-R
  x_mm: 1131.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G24-L
  x_mm: 1168.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G24-P
  x_mm: 1175.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G24-R
  x_mm: 1181.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G25-L
  x_mm: 1218.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G25-P
  x_mm: 1225.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G25-R
  x_mm: 1231.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G26-L
  x_mm: 1268.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G26-P
  x_mm: 1275.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G26-R
  x_mm: 1281.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G27-L
  x_mm: 1318.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G27-P
  x_mm: 1325.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G27-R
  x_mm: 1331.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G28-L
  x_mm: 1368.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G28-P
  x_mm: 1375.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G28-R
  x_mm: 1381.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G29-L
  x_mm: 1418.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G29-P
  x_mm: 1425.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G29-R
  x_mm: 1431.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G30-L
  x_mm: 1468.65
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G30-P
  x_mm: 1475.0
  y_mm: 50.0
  through_diameter_mm: 4.2
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
- hole_id: B-G30-R
  x_mm: 1481.35
  y_mm: 50.0
  through_diameter_mm: 2.5
  countersink_outer_diameter_mm: 3.8109
  countersink_angle_deg: 100.0
  depth_tolerance_mm: 0.05
