# The default terrain taxonomy of a store, written to <store>/taxonomy.yaml by the first label
# event. Labels are terrain names; every terrain belongs to one of SAIL-R's four classes.
# Terrains: BorealTC's five (asphalt, flooring, ice, sandy_loam, snow) and the simulator's six
# (asphalt, ice, gravel, grass, sand, mud).
name: terrainlog-default
classes:
  high_friction:
    description: rigid ground that grips (pavement, indoor floors)
  low_friction:
    description: rigid ground that slips
  deformable:
    description: ground that gives way and springs back or compacts under a foot or wheel
  granular:
    description: loose grains that shift and flow under load
terrains:
  asphalt:
    class: high_friction
    description: paved road (BorealTC, simulator)
  flooring:
    class: high_friction
    description: indoor floor (BorealTC)
  ice:
    class: low_friction
    description: frozen ground (BorealTC, simulator)
  snow:
    class: deformable
    description: snow cover that compacts under the wheels (BorealTC)
  grass:
    class: deformable
    description: turf over soil (simulator)
  mud:
    class: deformable
    description: wet soft soil (simulator)
  sandy_loam:
    class: granular
    description: loose sandy soil (BorealTC)
  gravel:
    class: granular
    description: loose stones (simulator)
  sand:
    class: granular
    description: dry sand (simulator)
attributes:
  softness:
    unit: "1"
    min: 0
    max: 1
    description: 0 for rigid ground, 1 for the softest ground (the simulator's softness)
  friction:
    unit: "1"
    min: 0
    max: 2
    description: static Coulomb friction coefficient between foot or wheel and ground
