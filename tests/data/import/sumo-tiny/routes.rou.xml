<?xml version="1.0" encoding="UTF-8"?>
<!-- hand-made demand for tiny.net.xml: routes, a route distribution, vehicles and flows -->
<routes>
    <vType id="car" vClass="passenger"/>
    <route id="r_mid" edges="in mid out"/>
    <route id="r_up" edges="in up down out"/>
    <routeDistribution id="side_mix">
        <route id="s_mid" edges="side mid out" probability="3"/>
        <route id="s_up" edges="side up down out" probability="1"/>
    </routeDistribution>
    <vehicle id="v0" depart="0" route="r_mid"/>
    <vehicle id="v1" depart="10" route="r_up" type="car"/>
    <vehicle id="v2" depart="310.5">
        <route edges="in mid out"/>
    </vehicle>
    <vehicle id="v3" depart="0:10:00" route="side_mix"/>
    <vehicle id="v4" depart="20" route="side_mix"/>
    <flow id="f_up" route="r_up" begin="0" end="900" vehsPerHour="120"/>
    <flow id="f_num" route="r_mid" begin="300" end="600" number="15"/>
    <flow id="f_side" begin="0" end="600" period="60">
        <route edges="side up down out"/>
    </flow>
    <person id="p0" depart="0">
        <walk edges="in mid"/>
    </person>
</routes>
