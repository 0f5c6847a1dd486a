<?xml version="1.0" encoding="UTF-8"?>
<!-- The catheter beside its insertion drive, for OSP's tools (libcosim's cosim command
     line, libcosimpy CosimExecution.from_osp_config_file, OSP's system editors).
     Build the three FMUs first (from the repository root): see examples/README.md.
     profile.v_command -> drive.v_command; drive.v_stage -> catheter.v_proximal;
     catheter.proximal.F_x -> drive.F_load (force feedback). The catheter runs the
     regularised Coulomb law (friction.law = 2), as the project's co-simulation does
     (models/cosim). Run by tests/test_hosts.py (libcosimpy). -->
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>0.001</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="profile" source="../build/InsertionProfile.fmu"/>
    <Simulator name="drive" source="../build/CatheterDrive.fmu"/>
    <Simulator name="catheter" source="../build/CatheterVessel.fmu">
      <InitialValues>
        <InitialValue variable="friction.law"><Integer value="2"/></InitialValue>
      </InitialValues>
    </Simulator>
  </Simulators>
  <Connections>
    <VariableConnection>
      <Variable simulator="profile" name="v_command"/>
      <Variable simulator="drive" name="v_command"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="drive" name="v_stage"/>
      <Variable simulator="catheter" name="v_proximal"/>
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="catheter" name="proximal.F_x"/>
      <Variable simulator="drive" name="F_load"/>
    </VariableConnection>
  </Connections>
</OspSystemStructure>
