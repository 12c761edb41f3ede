<?xml version="1.0"?>
<package format="2">
  <name>canopies_drake</name>
  <version>0.1.0</version>
  <description>Robot and vineyard models of canopies-drake.</description>
  <maintainer email="canopies-drake@example.org">canopies-drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
