<?xml version="1.0" encoding="UTF-8"?>
<!-- sources/buildDescription.xml of the toy FMU (FMI 3.0): the shared layer and the toy model, C99.
     The importer provides the FMI 3.0 headers; the binary needs the C maths library. -->
<fmiBuildDescription fmiVersion="3.0">
  <BuildConfiguration modelIdentifier="toy">
    <SourceFileSet language="C99">
      <SourceFile name="fmi3Functions.c"/>
      <SourceFile name="model_common.c"/>
      <SourceFile name="model.c"/>
    </SourceFileSet>
    <Library name="m"/>
  </BuildConfiguration>
</fmiBuildDescription>
