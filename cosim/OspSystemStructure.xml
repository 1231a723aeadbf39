<?xml version="1.0" encoding="utf-8"?>
<!--
  System-level example: PSE.fmu (preset C: tether 1's climber goes up, tether 2's goes
  down) driven by two ClimberDrive.fmu instances (speed profile with end limits).
  Each drive reads its climber's position and commands its speed.  The tracks are
  10 km long so that a run of a few hundred seconds shows ramp, cruise, braking and
  the stop at the limit.  Build the FMUs next to this file first:
      pse fmu build C -o PSE.fmu && pse fmu build-drive -o ClimberDrive.fmu
  (cosim/run_libcosim.py does that into a temporary directory).
-->
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>1.0</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="pse" source="PSE.fmu" stepSize="1.0">
      <InitialValues>
        <InitialValue variable="solver.dt"><Real value="1.0"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="drive1" source="ClimberDrive.fmu" stepSize="1.0">
      <InitialValues>
        <InitialValue variable="speed_max"><Real value="50.0"/></InitialValue>
        <InitialValue variable="acceleration"><Real value="0.5"/></InitialValue>
        <InitialValue variable="start_time"><Real value="0.0"/></InitialValue>
        <InitialValue variable="position_min"><Real value="890000.0"/></InitialValue>
        <InitialValue variable="position_max"><Real value="900000.0"/></InitialValue>
        <InitialValue variable="position"><Real value="900000.0"/></InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="drive2" source="ClimberDrive.fmu" stepSize="1.0">
      <InitialValues>
        <InitialValue variable="speed_max"><Real value="-50.0"/></InitialValue>
        <InitialValue variable="acceleration"><Real value="0.5"/></InitialValue>
        <InitialValue variable="start_time"><Real value="20.0"/></InitialValue>
        <InitialValue variable="position_min"><Real value="100000.0"/></InitialValue>
        <InitialValue variable="position_max"><Real value="110000.0"/></InitialValue>
        <InitialValue variable="position"><Real value="100000.0"/></InitialValue>
      </InitialValues>
    </Simulator>
  </Simulators>
  <Connections>
    <VariableConnection>
      <Variable simulator="drive1" name="speed"/>
      <Variable simulator="pse" name="tether[1].climber[1].speed"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="drive2" name="speed"/>
      <Variable simulator="pse" name="tether[2].climber[1].speed"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="pse" name="tether[1].climber[1].position"/>
      <Variable simulator="drive1" name="position"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="pse" name="tether[2].climber[1].position"/>
      <Variable simulator="drive2" name="position"/>
    </VariableConnection>
  </Connections>
</OspSystemStructure>
