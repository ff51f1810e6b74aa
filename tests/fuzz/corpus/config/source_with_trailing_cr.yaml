# umbrad on tmbrad
defaults:
  scene: s}
cameras:
  - name: dgg-gggggggggg-gggggzggggggggggg-gpolicyggggggg____g
    source: ../NU../rlk