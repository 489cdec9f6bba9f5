# written by make_layouts.py (see its docstring)
track:
  version: 1.0
  lanesFirstWithLastConnected: false
  start:
    position: [21.233402, -21.418236, 0.0]
    orientation: [0.0, 0.0, 0.6]
  left:
  - position: [17.561628, -21.931046, 0.0]
    class: invisible
  - position: [21.688306, -19.107833, 0.0]
    class: small-orange
  - position: [24.783314, -16.990424, 0.0]
    class: small-orange
  - position: [40.391945, -2.251109, 0.0]
    class: yellow
  - position: [38.740629, 1.61521, 0.0]
    class: yellow
  - position: [35.735435, 4.555292, 0.0]
    class: yellow
  - position: [31.833878, 6.121536, 0.0]
    class: yellow
  - position: [27.629934, 6.075495, 0.0]
    class: yellow
  - position: [23.763615, 4.424179, 0.0]
    class: yellow
  - position: [20.823533, 1.418985, 0.0]
    class: yellow
  - position: [19.257289, -2.482572, 0.0]
    class: yellow
  - position: [19.30333, -6.686516, 0.0]
    class: yellow
  - position: [20.954646, -10.552835, 0.0]
    class: yellow
  - position: [23.95984, -13.492917, 0.0]
    class: yellow
  - position: [43.147032, -4.427129, 0.0]
    class: small-orange
  - position: [47.27371, -1.603917, 0.0]
    class: small-orange
  - position: [51.400388, 1.219296, 0.0]
    class: small-orange
  right:
  - position: [19.424948, -24.654653, 0.0]
    class: invisible
  - position: [23.551626, -21.831441, 0.0]
    class: small-orange
  - position: [26.646634, -19.714032, 0.0]
    class: small-orange
  - position: [29.608055, -21.748891, 0.0]
    class: blue
  - position: [31.259371, -25.61521, 0.0]
    class: blue
  - position: [34.264565, -28.555292, 0.0]
    class: blue
  - position: [38.166122, -30.121536, 0.0]
    class: blue
  - position: [42.370066, -30.075495, 0.0]
    class: blue
  - position: [46.236385, -28.424179, 0.0]
    class: blue
  - position: [49.176467, -25.418985, 0.0]
    class: blue
  - position: [50.742711, -21.517428, 0.0]
    class: blue
  - position: [50.69667, -17.313484, 0.0]
    class: blue
  - position: [49.045354, -13.447165, 0.0]
    class: blue
  - position: [46.04016, -10.507083, 0.0]
    class: blue
  - position: [45.010352, -7.150737, 0.0]
    class: small-orange
  - position: [49.13703, -4.327524, 0.0]
    class: small-orange
  - position: [53.263708, -1.504312, 0.0]
    class: small-orange
  time_keeping:
  - position: [33.588394, -9.936661, 0.0]
    class: timekeeping
  - position: [36.411606, -14.063339, 0.0]
    class: timekeeping
  unknown:
  - position: [52.332048, -0.142508, 0.0]
    class: small-orange
  - position: [32.797779, -11.083364, 0.0]
    class: big-orange
  - position: [35.056349, -14.384706, 0.0]
    class: big-orange
  - position: [34.943651, -9.615294, 0.0]
    class: big-orange
  - position: [37.202221, -12.916636, 0.0]
    class: big-orange
  - position: [35.93166, -13.361804, 0.0]
    class: yellow
  - position: [33.892021, -15.446613, 0.0]
    class: yellow
  - position: [32.805462, -18.153262, 0.0]
    class: yellow
  - position: [32.837402, -21.069687, 0.0]
    class: yellow
  - position: [33.982979, -23.75189, 0.0]
    class: yellow
  - position: [36.067788, -25.791529, 0.0]
    class: yellow
  - position: [38.774437, -26.878088, 0.0]
    class: yellow
  - position: [41.690862, -26.846148, 0.0]
    class: yellow
  - position: [44.373065, -25.700571, 0.0]
    class: yellow
  - position: [46.412704, -23.615762, 0.0]
    class: yellow
  - position: [47.499263, -20.909113, 0.0]
    class: yellow
  - position: [47.467323, -17.992688, 0.0]
    class: yellow
  - position: [46.321746, -15.310485, 0.0]
    class: yellow
  - position: [44.236937, -13.270846, 0.0]
    class: yellow
  - position: [41.530288, -12.184287, 0.0]
    class: yellow
  - position: [38.613863, -12.216227, 0.0]
    class: yellow
  - position: [34.06834, -10.638196, 0.0]
    class: blue
  - position: [36.107979, -8.553387, 0.0]
    class: blue
  - position: [37.194538, -5.846738, 0.0]
    class: blue
  - position: [37.162598, -2.930313, 0.0]
    class: blue
  - position: [36.017021, -0.24811, 0.0]
    class: blue
  - position: [33.932212, 1.791529, 0.0]
    class: blue
  - position: [31.225563, 2.878088, 0.0]
    class: blue
  - position: [28.309138, 2.846148, 0.0]
    class: blue
  - position: [25.626935, 1.700571, 0.0]
    class: blue
  - position: [23.587296, -0.384238, 0.0]
    class: blue
  - position: [22.500737, -3.090887, 0.0]
    class: blue
  - position: [22.532677, -6.007312, 0.0]
    class: blue
  - position: [23.678254, -8.689515, 0.0]
    class: blue
  - position: [25.763063, -10.729154, 0.0]
    class: blue
  - position: [28.469712, -11.815713, 0.0]
    class: blue
  - position: [31.386137, -11.783773, 0.0]
    class: blue
