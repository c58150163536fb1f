# The paper's Cross Marker Position (CMP) board. Board frame: origin at the plate centre, x toward
# the receiver's right, y toward its front, z up out of the plate. Sizes and centres in metres;
# a marker's size is its black square's side (border included).
dictionary: DICT_4X4_50
plate_size_m: [0.26, 0.26]
markers:
  - {id: 0, size_m: 0.070, centre_m: [0.0, 0.0], name: centre}
  - {id: 1, size_m: 0.030, centre_m: [0.0, 0.100], name: front}
  - {id: 2, size_m: 0.030, centre_m: [0.100, 0.0], name: right}
  - {id: 3, size_m: 0.030, centre_m: [0.0, -0.100], name: back}
  - {id: 4, size_m: 0.030, centre_m: [-0.100, 0.0], name: left}
