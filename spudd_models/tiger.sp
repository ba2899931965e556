// Tiger (Kaelbling, Littman & Cassandra 1998) in the Symbolic Perseus dialect.
// Written for sperseus. Optimal value at the uniform belief with discount 0.95: 19.37.

(variables (tiger left right))
(observations (growl hearLeft hearRight))

init (tiger (left (0.5)) (right (0.5)))

dd noisyEars
  (tiger' (left  (growl' (hearLeft (0.85)) (hearRight (0.15))))
          (right (growl' (hearLeft (0.15)) (hearRight (0.85)))))
enddd

dd uninformative (growl' (hearLeft (0.5)) (hearRight (0.5))) enddd
dd reset (tiger' (left (0.5)) (right (0.5))) enddd

action listen
  tiger (SAMEtiger)
  observe growl (noisyEars) endobserve
  cost (1)
endaction

action openLeft
  tiger (reset)
  observe growl (uninformative) endobserve
  cost (tiger (left (100)) (right (-10)))
endaction

action openRight
  tiger (reset)
  observe growl (uninformative) endobserve
  cost (tiger (left (-10)) (right (100)))
endaction

reward (0)
discount 0.95
tolerance 0.001
