# PacSim-style oval written for fsactors tests
track:
  version: 1.0
  lanesFirstWithLastConnected: true
  start:
    position: [-1.0, -8.0, 0.0]
    orientation: [0.0, 0.0, 0.0]
  left:
  - position: [2.86, -6.25, 0.0]
    class: blue
  - position: [5.0, -6.25, 0.0]
    class: big-orange
  - position: [5.71, -6.25, 0.0]
    class: blue
  - position: [8.57, -6.25, 0.0]
    class: blue
  - position: [11.43, -6.25, 0.0]
    class: blue
  - position: [12.0, -6.25, 0.0]
    class: invisible
  - position: [14.29, -6.25, 0.0]
    class: blue
  - position: [17.14, -6.25, 0.0]
    class: blue
  - position: [20.0, -6.25, 0.0]
    class: blue
  - position: [22.14, -5.87, 0.0]
    class: blue
  - position: [24.02, -4.79, 0.0]
    class: blue
  - position: [25.41, -3.12, 0.0]
    class: blue
  - position: [26.16, -1.09, 0.0]
    class: blue
  - position: [26.16, 1.09, 0.0]
    class: blue
  - position: [25.41, 3.12, 0.0]
    class: blue
  - position: [24.02, 4.79, 0.0]
    class: blue
  - position: [22.14, 5.87, 0.0]
    class: blue
  - position: [20.0, 6.25, 0.0]
    class: blue
  - position: [17.14, 6.25, 0.0]
    class: blue
  - position: [14.29, 6.25, 0.0]
    class: blue
  - position: [11.43, 6.25, 0.0]
    class: blue
  - position: [8.57, 6.25, 0.0]
    class: blue
  - position: [5.71, 6.25, 0.0]
    class: blue
  - position: [2.86, 6.25, 0.0]
    class: blue
  - position: [0.0, 6.25, 0.0]
    class: blue
  - position: [-2.14, 5.87, 0.0]
    class: blue
  - position: [-4.02, 4.79, 0.0]
    class: blue
  - position: [-5.41, 3.13, 0.0]
    class: blue
  - position: [-6.16, 1.09, 0.0]
    class: blue
  - position: [-6.16, -1.09, 0.0]
    class: blue
  - position: [-5.41, -3.12, 0.0]
    class: blue
  - position: [-4.02, -4.79, 0.0]
    class: blue
  - position: [-2.14, -5.87, 0.0]
    class: blue
  right:
  - position: [2.86, -9.75, 0.0]
    class: yellow
  - position: [5.0, -9.75, 0.0]
    class: big-orange
  - position: [5.71, -9.75, 0.0]
    class: yellow
  - position: [8.57, -9.75, 0.0]
    class: yellow
  - position: [11.43, -9.75, 0.0]
    class: yellow
  - position: [14.29, -9.75, 0.0]
    class: yellow
  - position: [17.14, -9.75, 0.0]
    class: yellow
  - position: [20.0, -9.75, 0.0]
    class: yellow
  - position: [22.52, -9.42, 0.0]
    class: yellow
  - position: [24.88, -8.44, 0.0]
    class: yellow
  - position: [26.89, -6.89, 0.0]
    class: yellow
  - position: [28.44, -4.88, 0.0]
    class: yellow
  - position: [29.42, -2.52, 0.0]
    class: yellow
  - position: [29.75, 0.0, 0.0]
    class: yellow
  - position: [29.42, 2.52, 0.0]
    class: yellow
  - position: [28.44, 4.87, 0.0]
    class: yellow
  - position: [26.89, 6.89, 0.0]
    class: yellow
  - position: [24.88, 8.44, 0.0]
    class: yellow
  - position: [22.52, 9.42, 0.0]
    class: yellow
  - position: [20.0, 9.75, 0.0]
    class: yellow
  - position: [17.14, 9.75, 0.0]
    class: yellow
  - position: [14.29, 9.75, 0.0]
    class: yellow
  - position: [11.43, 9.75, 0.0]
    class: yellow
  - position: [8.57, 9.75, 0.0]
    class: yellow
  - position: [5.71, 9.75, 0.0]
    class: yellow
  - position: [2.86, 9.75, 0.0]
    class: yellow
  - position: [0.0, 9.75, 0.0]
    class: yellow
  - position: [-2.52, 9.42, 0.0]
    class: yellow
  - position: [-4.87, 8.44, 0.0]
    class: yellow
  - position: [-6.89, 6.89, 0.0]
    class: yellow
  - position: [-8.44, 4.88, 0.0]
    class: yellow
  - position: [-9.42, 2.52, 0.0]
    class: yellow
  - position: [-9.75, 0.0, 0.0]
    class: yellow
  - position: [-9.42, -2.52, 0.0]
    class: yellow
  - position: [-8.44, -4.87, 0.0]
    class: yellow
  - position: [-6.89, -6.89, 0.0]
    class: yellow
  - position: [-4.88, -8.44, 0.0]
    class: yellow
  - position: [-2.52, -9.42, 0.0]
    class: yellow
  time_keeping:
  - position: [5.0, -5.5, 0.0]
    class: timekeeping
  - position: [5.0, -10.5, 0.0]
    class: timekeeping
  unknown:
  - position: [-3.0, -6.0, 0.0]
    class: small-orange
  - position: [-3.0, -10.0, 0.0]
    class: small-orange
  - position: [30.0, 0.0, 0.0]
    class: unknown
